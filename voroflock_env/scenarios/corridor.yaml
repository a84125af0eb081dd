# A wall across the map with a single gap of 1.6 m: the flock (about 4-5 m wide at d = 1)
# has to squeeze through in single file or pairs and re-form on the other side.
name: corridor
description: "A wall across the map with one 1.6 m gap, narrower than the flock"
map:
  bounds: [0.0, 0.0, 30.0, 16.0]
  goal: [26.0, 8.0]
  obstacles:
    - [[14.0, 0.0], [15.0, 0.0], [15.0, 7.2], [14.0, 7.2]]
    - [[14.0, 8.8], [15.0, 8.8], [15.0, 16.0], [14.0, 16.0]]
vehicles:
  count: 16
  radius: 0.1
  start:
    region: [2.0, 4.5, 7.0, 11.5]
    spacing: 0.7
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 900, goal_radius: 3.0}
