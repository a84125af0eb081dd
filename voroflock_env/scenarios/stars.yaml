# Procedural: a new 30 m x 30 m map with 5 spiky stars (9-13 spikes, deep notches: concave
# pockets a vehicle fits in) at every reset.  The map family of issue 13, where the paper's
# rule leaves vehicles stalled in the notches (python benchmarks/progress_rule.py).
name: stars
description: "Procedural map: 5 spiky star obstacles on 30 m x 30 m, new at every reset"
procedural: {size: 30.0, obstacles: 5, obstacle_size: [2.5, 3.5], shapes: {spiky_star: 1}}
vehicles:
  count: 20
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1200, goal_radius: 3.0}
