# CI smoke run of the RLlib backend: a few PPO iterations on a small random map, one env runner
# (a Ray worker) sampling while the learner runs in the driver.
#   voroflock train configs/train/rllib_smoke.yaml --out runs/rllib/smoke
backend: rllib
scenario: random
overrides:
  procedural: {size: 10.0, obstacles: 2}
  vehicles: {count: 4}
  episode: {max_steps: 60}
env_runners: 1
envs_per_env_runner: 1
num_cpus: 2                    # the local Ray this run starts (ignored with address)
address: null
total_timesteps: 1536          # agent-transitions: 3 iterations of 512
seed: 0
mode: filter_eval
ppo:
  train_batch_size_per_learner: 512
  minibatch_size: 256
  num_epochs: 2
model: {fcnet_hiddens: [32, 32], free_log_std: true, log_std_init: -1.0}
eval_every: 1024
eval_episodes: 1
eval_max_steps: 40
checkpoint_every: 1024
torch_threads: 1
