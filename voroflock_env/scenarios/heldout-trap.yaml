# Held-out evaluation maps of the 'trap' family (issue 16): U- and C-traps 7-9 m wide, 5-6.5 m deep (training 4-7 m, 2.5-5 m).
# Parameter ranges training on 'families' never draws; evaluate on seeds training never used.
name: heldout-trap
description: "Held-out trap maps: U- and C-traps 7-9 m wide, 5-6.5 m deep (training 4-7 m, 2.5-5 m)"
procedural:
  size: 24.0
  families: {trap: {width: [7.0, 9.0], depth: [5.0, 6.5]}}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
