# A wall with two gaps far apart and the goal just behind the middle of the wall: the
# shortest-path field splits the flock between the gaps; it rejoins at the goal.
name: two-gaps
description: "A wall with two 2 m gaps 20 m apart; the goal is behind the middle of the wall"
map:
  bounds: [0.0, 0.0, 30.0, 24.0]
  goal: [15.0, 18.0]
  obstacles:
    - [[0.0, 12.0], [4.0, 12.0], [4.0, 13.0], [0.0, 13.0]]
    - [[6.0, 12.0], [24.0, 12.0], [24.0, 13.0], [6.0, 13.0]]
    - [[26.0, 12.0], [30.0, 12.0], [30.0, 13.0], [26.0, 13.0]]
vehicles:
  count: 16
  radius: 0.1
  start:
    region: [12.0, 2.0, 18.0, 7.0]
    spacing: 0.7
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1200, goal_radius: 3.0}
