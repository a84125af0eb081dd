backend: sb3
scenario: random
overrides: {}
total_timesteps: 1228800
seed: 0
mode: residual
filter_penalty: 1.0
eval_every: 122880
eval_episodes: 5
eval_scenarios:
- random
eval_max_steps: 400
torch_threads: 1
checkpoint_every: 245760
copies: 2
subprocess: false
vector_env: true
bc_demos: null
bc_epochs: 10
bc_learning_rate: 0.001
ppo:
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  vf_coef: 0.5
  clip_range: 0.2
  max_grad_norm: 0.5
  target_kl: null
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -1.0
