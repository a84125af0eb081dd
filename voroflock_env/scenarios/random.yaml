# Procedural: a new 20 m x 20 m map with 5 random non-convex obstacles at every reset
# (Scenario.realize(rng) -> generate_random_scenario).  The generator puts the start region in
# a random corner and the goal near the opposite one; there is no `map` section.
name: random
description: "Procedural map: 5 random non-convex obstacles on 20 m x 20 m, new at every reset"
procedural: {size: 20.0, obstacles: 5, obstacle_size: [1.0, 2.5]}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 800, goal_radius: 3.0}
