# Issue 14's single-env size: 1000 integrator vehicles in an open 80 m x 80 m field, started on a
# hexagonal patch at spacing d in the lower left, goal in the upper right (benchmarks/run_speed.py;
# `voroflock run benchmarks/open_field_1000.yaml --steps 20` runs it through the CLI).
name: open-field-1000
description: "1000 vehicles in an open 80 m x 80 m field (the single-env speed benchmark)"
map:
  bounds: [0.0, 0.0, 80.0, 80.0]
  goal: [75.0, 75.0]
  obstacles: []
vehicles:
  count: 1000
  radius: 0.1
  start: {region: [4.0, 4.0, 38.0, 38.0], spacing: 1.0}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 600, goal_radius: 3.0}
