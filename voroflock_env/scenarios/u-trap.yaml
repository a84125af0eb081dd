# The classic local-minimum trap of potential fields: a U whose cup faces the start, with the
# goal behind its bottom.  The navigation function has no local minimum, so the flock leaves
# the cup around its arms.
name: u-trap
description: "A concave U-shaped obstacle opening towards the start, goal behind its bottom"
map:
  bounds: [0.0, 0.0, 30.0, 20.0]
  goal: [25.0, 10.0]
  obstacles:
    - [[12.5, 14.0], [17.5, 14.0], [17.5, 6.0], [12.5, 6.0], [12.5, 6.6], [16.9, 6.6], [16.9, 13.4], [12.5, 13.4]]
vehicles:
  count: 16
  radius: 0.1
  start:
    region: [2.0, 7.0, 7.0, 13.0]
    spacing: 0.7
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
