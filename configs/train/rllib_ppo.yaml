# RLlib PPO on the task of the SB3 policy shipped before issue 16 (configs/train/ppo_integrator.yaml):
# integrator vehicles on the procedural `random` scenario (10 vehicles, a new 20 m x 20 m map
# with 5 non-convex obstacles at every reset), trained as a residual on the Voronoi policy
# (executed action = Voronoi action + policy action, norm clipped to 1), one policy shared by all
# vehicles, two env runners (Ray workers) sampling in parallel.
#
#   voroflock train configs/train/rllib_ppo.yaml --out runs/rllib/rllib_ppo-seed0
#   voroflock benchmark --scenarios random --policies voronoi,rllib:runs/rllib/rllib_ppo-seed0+filter
#
# On an existing cluster set `address: HOST:PORT` (or run with RAY_ADDRESS set and `address: auto`)
# and raise env_runners to the cluster's spare CPUs.
backend: rllib
scenario: random
overrides: {}
env_runners: 2                 # Ray workers sampling; the learner runs in the driver
envs_per_env_runner: 1
num_cpus: null                 # local Ray: all cores
address: null
total_timesteps: 614400        # agent-transitions (vehicle-steps): 60 iterations of 10240
seed: 0                        # env copies: seeds 0 and 1, then each copy's own generator
mode: residual
ppo:
  lr: 3.0e-4
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  vf_clip_param: 10.0
  vf_loss_coeff: 0.5
  entropy_coeff: 0.0
  grad_clip: 0.5
  train_batch_size_per_learner: 10240   # agent-transitions per iteration
  minibatch_size: 512
  num_epochs: 5
model:
  fcnet_hiddens: [64, 64]
  fcnet_activation: tanh
  vf_share_layers: false
  free_log_std: true           # a state-independent exploration noise, as in SB3 ...
  log_std_init: -1.0           # ... starting small around the Voronoi action (std 0.37)
eval_every: 122880
eval_episodes: 5               # env seeds 2 000 000 .. 2 000 004 (the SB3 run's evaluation episodes)
eval_max_steps: 400
checkpoint_every: 204800
torch_threads: 1
