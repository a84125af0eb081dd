# The shipped car policy (`ppo:car`, filtered `ppo:car+filter`: the same actions), a guarded
# residual on car-like vehicles (pymunk, waypoint mode) on the map-family mix (`car-families`,
# the car variants' 8-connected f): residual PPO on `voronoi:car-queue` (the car-aware step with
# yielding, holding and turning: the analytic car policy that gathers on every car built-in) whose
# sum (policy's + base's waypoint) is executed only where it descends (f < f(p_i) - eps inside
# W_i) and the car's planner reaches it this period, the base's waypoint elsewhere
# (`residual_guard: true`, voroflock_env.safety.descent_guard).
#
#   voroflock train configs/train/ppo_car.yaml --out baselines/models/ppo_car
#
# The same recipe on voronoi:car-yield and the 4-connected f (the shipped policy until
# 2026-12-25) is configs/train/ppo_car_yield.yaml; the first car policy, an unguarded residual on
# voronoi:car, configs/train/ppo_car_unguarded.yaml.
#
# docs/results/cars.md.
scenario: car-families
overrides: {}                   # the car variants' 8-connected f
copies: 2
subprocess: false
vector_env: false              # cars: per-copy envs
total_timesteps: 153600        # agent-transitions (car-steps): 120 PPO iterations
seed: 0                        # training env seeds 0 and 1, then each copy's own generator
mode: residual
residual_base: voronoi:car-queue
residual_guard: true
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
eval_every: 25600              # 6 evaluations on car-families seeds 2,000,000+ (never benchmark seeds)
eval_episodes: 4
eval_max_steps: 300
checkpoint_every: 25600
keep_best: true                # model.zip: the best evaluation (success, then return); final_model.zip the last
torch_threads: 1
