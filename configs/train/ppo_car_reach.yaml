# A car policy trained through the reachable filter: residual PPO on the car-aware step with
# yielding (`residual_base: voronoi:car-yield`), the sum (policy's + base's waypoint) projected
# by the `safe+reachable` safety filter in the loop (`residual_filtered: true`: the policy learns
# what the filter makes of its residual; a waypoint the car cannot reach inside W_i becomes the
# nearest one it can), with a reward penalty on the filter's correction.  Evaluate it as
# `ppo:PATH+filter:reach` (the filter it trained through).
#
#   voroflock train configs/train/ppo_car_reach.yaml --out runs/ppo_car_reach
#
# docs/training.md.
scenario: car-families
overrides: {controller.connectivity: 4}   # the f it was trained on (car variants: 8 since 2026-12-25)
copies: 2
subprocess: false
vector_env: false              # cars: per-copy envs
total_timesteps: 76800         # agent-transitions (car-steps): 60 PPO iterations
seed: 0                        # training env seeds 0 and 1, then each copy's own generator
mode: residual
residual_base: voronoi:car-yield
residual_filtered: true
filter_mode: safe+reachable
filter_penalty: 0.1            # per unit of correction / u_max: a 0.1 m correction
                               # costs what 0.033 m of progress in f earns (u_max = 0.3 m)
bc_demos: null
ppo:
  learning_rate: 3.0e-4
  n_steps: 64                  # per sub-env: 64 x 20 cars = 1280 transitions per iteration
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
eval_every: 0                  # only at the end (a car evaluation episode costs minutes)
eval_episodes: 2
eval_max_steps: 300
checkpoint_every: 25600
torch_threads: 1
