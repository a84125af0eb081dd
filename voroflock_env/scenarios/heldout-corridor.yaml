# Held-out evaluation maps of the 'corridor' family (issue 16): a corridor 1.0-1.2 m wide (training 1.2-2.5 m) through a barrier 6-8 m deep (training 2-6 m).
# Parameter ranges training on 'families' never draws; evaluate on seeds training never used.
name: heldout-corridor
description: "Held-out corridor maps: a corridor 1.0-1.2 m wide (training 1.2-2.5 m) through a barrier 6-8 m deep (training 2-6 m)"
procedural:
  size: 24.0
  families: {corridor: {width: [1.0, 1.2], length: [6.0, 8.0]}}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
