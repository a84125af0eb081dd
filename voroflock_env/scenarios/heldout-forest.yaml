# Held-out evaluation maps of the 'forest' family (issue 16): forests of 22-30 small polygons, 0.4-0.7 m (training 8-20, 0.6-1.6 m).
# Parameter ranges training on 'families' never draws; evaluate on seeds training never used.
name: heldout-forest
description: "Held-out forest maps: forests of 22-30 small polygons, 0.4-0.7 m (training 8-20, 0.6-1.6 m)"
procedural:
  size: 24.0
  families: {forest: {count: [22, 30], size: [0.4, 0.7]}}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
