backend: rllib
scenario: random
overrides: {}
total_timesteps: 614400
seed: 0
mode: residual
filter_penalty: 1.0
eval_every: 122880
eval_episodes: 5
eval_scenarios:
- random
eval_max_steps: 400
torch_threads: 1
checkpoint_every: 204800
env_runners: 2
envs_per_env_runner: 1
num_cpus: null
address: null
ppo:
  lr: 0.0003
  gamma: 0.99
  lambda_: 0.95
  clip_param: 0.2
  vf_clip_param: 10.0
  vf_loss_coeff: 0.5
  entropy_coeff: 0.0
  use_kl_loss: false
  kl_coeff: 0.2
  kl_target: 0.01
  grad_clip: 0.5
  train_batch_size_per_learner: 10240
  minibatch_size: 512
  num_epochs: 5
model:
  fcnet_hiddens:
  - 64
  - 64
  fcnet_activation: tanh
  vf_share_layers: false
  free_log_std: true
  log_std_init: -1.0
