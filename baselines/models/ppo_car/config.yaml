backend: sb3
scenario: car-families
overrides: {}
total_timesteps: 153600
seed: 0
mode: residual
residual_base: voronoi:car-queue
residual_guard: true
filter_penalty: 1.0
filter_mode: safe
residual_filtered: false
eval_every: 25600
eval_episodes: 4
eval_scenarios:
- car-families
eval_max_steps: 300
eval_with_filter: null
torch_threads: 1
checkpoint_every: 25600
copies: 2
subprocess: false
vector_env: false
vector_workers: 1
bc_demos: null
bc_epochs: 10
bc_learning_rate: 0.001
eval_in_background: false
keep_best: true
ppo:
  learning_rate: 0.0003
  n_steps: 64
  batch_size: 256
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
    log_std_init: -2.0
