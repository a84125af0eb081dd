# A wall with two gaps far apart and the goal just behind the middle of the wall: the
# shortest-path field splits the flock between the gaps (8 + 8 with this symmetric start);
# it rejoins at the goal.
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
    # two rows of 8, symmetric about the ridge x = 15 of the navigation function
    positions:
      - [11.5, 3.0]
      - [12.5, 3.0]
      - [13.5, 3.0]
      - [14.5, 3.0]
      - [15.5, 3.0]
      - [16.5, 3.0]
      - [17.5, 3.0]
      - [18.5, 3.0]
      - [11.5, 3.9]
      - [12.5, 3.9]
      - [13.5, 3.9]
      - [14.5, 3.9]
      - [15.5, 3.9]
      - [16.5, 3.9]
      - [17.5, 3.9]
      - [18.5, 3.9]
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 900, goal_radius: 3.0}
