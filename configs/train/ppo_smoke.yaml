# CI smoke run of the SB3 trainer (baselines/training/sb3.py): a few thousand agent-transitions on a small random map.
#   voroflock train configs/train/ppo_smoke.yaml --out runs/ppo/smoke
scenario: random
overrides:
  procedural: {size: 10.0, obstacles: 2}
  vehicles: {count: 4}
  episode: {max_steps: 60}
copies: 1
total_timesteps: 4096          # agent-transitions: 4 PPO iterations of 256 steps x 4 vehicles
seed: 0
mode: filter_eval
ppo:
  n_steps: 256
  batch_size: 256
  n_epochs: 2
  policy_kwargs: {net_arch: [32, 32]}
eval_every: 2048
eval_episodes: 1
eval_max_steps: 40
checkpoint_every: 2048
torch_threads: 1
