# Held-out evaluation maps of the 'mixed' family (issue 16): a barrier and 9-14 forest obstacles (training 3-8).
# Parameter ranges training on 'families' never draws; evaluate on seeds training never used.
name: heldout-mixed
description: "Held-out mixed maps: a barrier and 9-14 forest obstacles (training 3-8)"
procedural:
  size: 24.0
  families: {mixed: {count: [9, 14]}}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
