# Held-out evaluation maps of the 'gaps' family (issue 16): walls with 2-3 narrow gaps (1.2-1.5 m; training 1.5-3 m), slanted 0.3-0.45 rad (training <= 0.3).
# Parameter ranges training on 'families' never draws; evaluate on seeds training never used.
name: heldout-gaps
description: "Held-out gaps maps: walls with 2-3 narrow gaps (1.2-1.5 m; training 1.5-3 m), slanted 0.3-0.45 rad (training <= 0.3)"
procedural:
  size: 24.0
  families: {gaps: {gaps: [2, 3], gap_width: [1.2, 1.5], slant: [0.3, 0.45]}}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
