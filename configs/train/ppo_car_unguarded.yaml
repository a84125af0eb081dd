# The first car policy (superseded; the model is no longer shipped: this config retrains it): car-like vehicles (pymunk, waypoint
# mode) on the map-family mix (`car-families`: the `families` maps with 10 default cars, a new map
# from a random family at every reset), trained as a residual on the car-aware Voronoi step
# (`residual_base: voronoi:car`: executed waypoint = voronoi:car's + the policy's, norm clipped to
# u_max).  Cars keep one ParallelEnv per copy (pymunk spaces are per env).
#
#   voroflock train configs/train/ppo_car_unguarded.yaml --out baselines/models/ppo_car_unguarded
#
# Why a residual on voronoi:car rather than the filter in the loop: a car env step costs
# 0.2-0.3 s here (planner, tracker and pymunk for 10 cars), so a 45-minute run sees ~10^5
# transitions, a tenth of what the integrator residual needed to reach its result; a policy
# learnt from scratch through the filter would still be near random at that budget, while the
# residual starts as voronoi:car (its mean is ~0 at initialisation).  Measured: 58 min on the
# 2-core machine while the integrator policy trained and benchmarks ran beside it (23
# agent-transitions/s); since issue 15's compiled planner and fused physics loop 3 min 23 s
# alone (400-416/s), deterministic, but not its model.zip (trained on an earlier main);
# docs/training.md.
scenario: car-families
overrides: {controller.connectivity: 4}   # the f it was trained on (car variants: 8 since 2026-12-25)
copies: 2
subprocess: false
vector_env: false              # cars: per-copy envs
total_timesteps: 76800         # agent-transitions (car-steps): 60 PPO iterations
seed: 0                        # training env seeds 0 and 1, then each copy's own generator
mode: residual
residual_base: voronoi:car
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
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}   # smaller noise than for integrators: a
                                                             # waypoint off the reachable set stops a car
eval_every: 0                  # only at the end (a car evaluation episode costs minutes)
eval_episodes: 2
eval_max_steps: 300
checkpoint_every: 25600
torch_threads: 1
