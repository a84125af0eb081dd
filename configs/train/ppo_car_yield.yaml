# A superseded car recipe (the model is no longer shipped: this config retrains it), a guarded
# residual on car-like vehicles (pymunk, waypoint mode) on the map-family mix (`car-families`:
# the `families` maps with 10 default cars, a new map from a random family at every reset):
# residual PPO on the car-aware step with yielding (`residual_base:
# voronoi:car-yield`) whose sum (policy's + base's waypoint) is executed only where it descends
# (f < f(p_i) - eps inside W_i) and the car's planner reaches it this period, the base's waypoint
# elsewhere (`residual_guard: true`, voroflock_env.safety.descent_guard): the network chooses
# among the moves eq. (3) allows and never stands where the car-aware step would move.
#
#   voroflock train configs/train/ppo_car_yield.yaml --out baselines/models/ppo_car_yield
#
# Cars keep one ParallelEnv per copy (pymunk spaces are per env).  The first car policy, an
# unguarded residual on voronoi:car, is configs/train/ppo_car_unguarded.yaml; the shipped one now,
# the same recipe on voronoi:car-queue, configs/train/ppo_car.yaml.
#
# docs/training.md.
scenario: car-families
overrides: {controller.connectivity: 4}   # the f it was trained on (car variants: 8 since 2026-12-25)
copies: 2
subprocess: false
vector_env: false              # cars: per-copy envs
total_timesteps: 153600        # agent-transitions (car-steps): 120 PPO iterations
seed: 0                        # training env seeds 0 and 1, then each copy's own generator
mode: residual
residual_base: voronoi:car-yield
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
