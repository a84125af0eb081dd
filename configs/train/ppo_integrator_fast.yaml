# The random-maps recipe (configs/train/ppo_integrator.yaml) on 32 env copies of one vector env:
# residual PPO on the procedural `random` scenario (10 vehicles, a new map at every reset), the
# same 5120 transitions per PPO iteration (16 steps x 320 sub-envs instead of 256 x 20), the
# Voronoi action of all 320 vehicles batched in one flock_step call.
#
#   voroflock train configs/train/ppo_integrator_fast.yaml --out runs/ppo_integrator_fast
#
# Measured on the 2-core development machine (other jobs running): 1 228 800 agent-transitions
# in 13.6 min, 1 511 agent-transitions/s with evaluation (the 2-copy recipe on the same code:
# 21 min, 978/s); final evaluation success 1.00, return 31.4.  Over 10 seed-matched episodes
# with the filter it gathers on `stars` 0.70 [0.35, 1.00] (the 2-copy recipe retrained on the same
# code: 0.90 [0.67, 1.00]) and on `corridor` 1.00 in 81.8 steps (86.5), both 0.00 on `two-gaps`:
# no better policy, a faster run.  It is not the shipped `ppo` (see docs/training.md).
#
# Why residual rather than the filter in the loop: in 60k-transition pilots (3 evaluation maps,
# 400 steps) the residual policy gathered 3/3 with return 23-25 from 25k transitions on (Voronoi
# alone: 2/3, return 12), while `mode: filter` (from scratch, ~1350/s) was at 1/3-2/3 with
# return 3-14 after 100k; the residual starts from the Voronoi behaviour (its mean is ~0 at
# initialisation) and only has to learn to go faster.  Its cost: no collision guarantee without
# the filter (a few vehicle contacts per episode early on, penalised by the reward).
scenario: random
overrides: {}
copies: 32                     # one vector env: 32 copies x 10 vehicles = 320 sub-envs
subprocess: false
vector_env: true               # every copy in one array program (baselines/training/sb3_vector.py)
total_timesteps: 1228800       # agent-transitions (vehicle-steps): 240 PPO iterations
seed: 0                        # training env seeds 0 .. 31 (copies), then each copy's own generator
mode: residual
bc_demos: null                 # behaviour cloning is meaningless for a residual (its target is 0)
ppo:
  learning_rate: 3.0e-4
  n_steps: 16                  # per sub-env: 16 x 320 sub-envs = 5120 transitions per iteration
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}   # small initial noise around Voronoi
eval_every: 122880             # 10 % of the run
eval_episodes: 5               # env seeds 2 000 000 .. 2 000 004
eval_max_steps: 400
checkpoint_every: 245760
torch_threads: 1
