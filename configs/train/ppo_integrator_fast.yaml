# The shipped PPO policy: integrator vehicles on the procedural `random` scenario (10 vehicles,
# a new 20 m x 20 m map with 5 non-convex obstacles at every reset), trained as a residual on
# the Voronoi policy (executed action = Voronoi action + policy action, norm clipped to 1; the
# observation is the env's).  Evaluated the same way; `ppo:PATH+filter` in the benchmark adds
# the safety filter on top (zero collisions by construction).
#
#   voroflock train configs/train/ppo_integrator.yaml --out baselines/models/ppo_integrator
#
# Throughput on the 2-core development machine (one torch thread; other jobs running, +-20 %):
# residual, 2 copies in one process: ~800 agent-transitions/s (the Voronoi controller is ~90 %
# of an env step); 1 843 200 agent-transitions = 360 PPO iterations take ~38 min of training plus
# ~2 min of evaluation: ~40 min in all; the shipped run uses 1 228 800 (240 iterations, ~26 min
# + evaluation).  Worker processes did not pay on 2 cores (subprocess off).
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
