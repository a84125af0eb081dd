# Fig. 6 of Lindhé, Ögren and Johansson (ICRA 2005): a group of cars, tightly parked at the
# start, loosens into the flock, passes between two ditches and gathers at a goal far to the
# right.  Car-like vehicles on pymunk, driven through the low-level waypoint controller; the
# ditches are unrecoverable (touching one is a crash).
name: paper-fig6
description: "Paper Fig. 6: 20 cars tightly parked, a passage between two ditches, the goal far right"
map:
  bounds: [0.0, 0.0, 30.0, 16.0]
  goal: [26.5, 8.0]
  obstacles:
    - [[11.0, 0.0], [16.5, 0.0], [17.5, 2.5], [16.0, 5.0], [15.2, 6.4], [13.5, 6.6], [12.2, 5.2], [11.5, 3.0]]
    - [[11.8, 16.0], [11.2, 13.5], [12.4, 10.6], [14.0, 9.4], [15.6, 9.7], [17.0, 11.5], [17.8, 14.0], [17.0, 16.0]]
vehicles:
  count: 20
  radius: 0.25
  start:
    positions:
      - [1.5, 6.35]
      - [2.1, 6.35]
      - [2.7, 6.35]
      - [3.3, 6.35]
      - [3.9, 6.35]
      - [1.5, 7.45]
      - [2.1, 7.45]
      - [2.7, 7.45]
      - [3.3, 7.45]
      - [3.9, 7.45]
      - [1.5, 8.55]
      - [2.1, 8.55]
      - [2.7, 8.55]
      - [3.3, 8.55]
      - [3.9, 8.55]
      - [1.5, 9.65]
      - [2.1, 9.65]
      - [2.7, 9.65]
      - [3.3, 9.65]
      - [3.9, 9.65]
controller: {d: 1.2, R: 3.5, k: 3.0, u_max: 0.5, epsilon: 1.0e-9, grid_resolution: 0.1}
dynamics: {model: car, action: waypoint}
episode: {max_steps: 400, goal_radius: 4.0}
