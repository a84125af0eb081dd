# The shipped PPO policy since issue 16: residual PPO on the map-family mix (`families`: scattered
# obstacles, walls with 1-3 gaps, corridors, U/C traps, forests, mixed; 24 m x 24 m, 10 vehicles,
# a new map from a random family at every reset), 32 env copies in one vector env.  The recipe is
# configs/train/ppo_integrator_fast.yaml's with the training maps changed; evaluation during
# training runs on `families` maps (seeds 2 000 000 + e), never on the held-out templates
# (`heldout-*`, which `voroflock train` refuses as training scenarios).
#
#   voroflock train configs/train/ppo_families.yaml --out baselines/models/ppo_integrator
#
# Measured on the 2-core development machine (the shipped run, a car training and benchmarks on the
# other core): 44.6 min, 464 agent-transitions/s with evaluation (584 without); last evaluation
# (the best) success 1.00, return 32.8.  Rerun alone with the compiled controller (issue 14):
# 4.7 min, 4,392/s with evaluation (5,395 without), the same model bit for bit.  On the slower
# machine of 2026-12-22 (same-run A/B, back to back): one process 3,604/s, `vector_workers: 2`
# 3,969/s, and with the segment candidate grid 4,408/s: the same history and model.zip bit for bit.
# Later that day (the same kind of machine, faster): the previous main 5,602-5,827/s, the compiled
# pattern search 5,805/s, then 6,520/s between two runs with the next maps drawn during PPO's
# update (the blocks' prepare_maps): 7,261/s and 6,765/s.  The same model.zip in every run.
# Benchmarks: docs/results/learned.md.
scenario: families
overrides: {}
copies: 32                     # one vector env: 32 copies x 10 vehicles = 320 sub-envs
subprocess: false
vector_env: true
total_timesteps: 1228800       # agent-transitions (vehicle-steps): 240 PPO iterations
seed: 0                        # training env seeds 0 .. 31 (copies), then each copy's own generator
mode: residual
bc_demos: null
ppo:
  learning_rate: 3.0e-4
  n_steps: 16                  # per sub-env: 16 x 320 sub-envs = 5120 transitions per iteration
  batch_size: 512
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], log_std_init: -1.0}   # small initial noise around Voronoi
eval_every: 122880             # 10 % of the run
eval_episodes: 6               # env seeds 2 000 000 .. 2 000 005 (one map per family on average)
eval_max_steps: 600
checkpoint_every: 245760
vector_workers: 2              # two worker processes of 16 copies each (the same transitions)
eval_in_background: true       # evaluations in a worker process on a policy snapshot, beside the
                               # learner (the same results as in line; off the training clock)
keep_best: true                # model.zip: the best evaluation's model (success, then return); the
                               # unfiltered residual's return falls late in this run (more contacts)
torch_threads: 1
