# The recipe of the PPO policy shipped before issue 16 (the shipped `ppo` is now trained on the map
# families: configs/train/ppo_families.yaml): integrator vehicles on the procedural `random` scenario (10 vehicles,
# a new 20 m x 20 m map with 5 non-convex obstacles at every reset), trained as a residual on
# the Voronoi policy (executed action = Voronoi action + policy action, norm clipped to 1; the
# observation is the env's).  Evaluated the same way; `ppo:PATH+filter` in the benchmark adds
# the safety filter on top (zero collisions by construction).
#
#   voroflock train configs/train/ppo_integrator.yaml --out runs/ppo_integrator
#
# Throughput on the 2-core development machine (one torch thread; other jobs running, +-20 %):
# the two copies are one vector env (vector_env: true, the same transitions as two ParallelEnvs);
# 1 228 800 agent-transitions (240 PPO iterations) took 21 min with evaluation (978/s) on the
# code of issue 14; the shipped model was trained before issue 13 at 719/s (28.6 min), so this
# config no longer reproduces it bit for bit (the Voronoi action it is a residual on changed).
# configs/train/ppo_integrator_fast.yaml is the same recipe on 32 copies (13.6 min).
#
# Why residual rather than the filter in the loop: in 60k-transition pilots (3 evaluation maps,
# 400 steps) the residual policy gathered 3/3 with return 23-25 from 25k transitions on (Voronoi
# alone: 2/3, return 12), while `mode: filter` (from scratch, ~1350/s) was at 1/3-2/3 with
# return 3-14 after 100k; the residual starts from the Voronoi behaviour (its mean is ~0 at
# initialisation) and only has to learn to go faster.  Its cost: no collision guarantee without
# the filter (a few vehicle contacts per episode early on, penalised by the reward).
scenario: random
overrides: {}
copies: 2
subprocess: false
vector_env: true               # both copies in one array program: the same transitions as two ParallelEnvs
total_timesteps: 1228800       # agent-transitions (vehicle-steps): 240 PPO iterations
seed: 0                        # training env seeds 0 and 1 (copies), then each copy's own generator
mode: residual
bc_demos: null                 # behaviour cloning is meaningless for a residual (its target is 0)
ppo:
  learning_rate: 3.0e-4
  n_steps: 256                 # per sub-env: 256 x 20 vehicles = 5120 transitions per iteration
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
