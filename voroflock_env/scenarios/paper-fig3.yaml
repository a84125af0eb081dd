# Fig. 3 of Lindhé, Ögren and Johansson (ICRA 2005): 20 vehicles among irregular, non-convex
# obstacles.  The map is docs/make_paper_figures.py's FIG3_BOUNDS / FIG3_GOAL / FIG3_OBSTACLES;
# the start is its 5 x 4 row-shifted lattice of pitch 0.8 m from (1.5, 1.5), written out.
name: paper-fig3
description: "Paper Fig. 3: 20 vehicles, four irregular obstacles, goal in the upper right"
map:
  bounds: [0.0, 0.0, 30.0, 30.0]
  goal: [27.0, 27.0]
  obstacles:
    - [[9, 12], [11, 9], [14, 8.5], [16, 10], [15, 12], [17, 14], [14, 16.5], [11, 16]]
    - [[3, 18], [8, 17], [8.5, 19], [5, 19.5], [5.5, 22], [9, 22.5], [8, 24], [2.5, 23]]
    - [[19, 4], [24, 3], [25, 7], [22, 6], [21, 9], [18, 8]]
    - [[21, 13], [25, 12], [26, 15], [24, 14.5], [23, 17], [21, 16]]
vehicles:
  count: 20
  radius: 0.1
  start:
    positions:
      - [1.5, 1.5]
      - [2.3, 1.5]
      - [3.1, 1.5]
      - [3.9000000000000004, 1.5]
      - [4.7, 1.5]
      - [1.9, 2.1928203230275507]
      - [2.7, 2.1928203230275507]
      - [3.5, 2.1928203230275507]
      - [4.300000000000001, 2.1928203230275507]
      - [5.1, 2.1928203230275507]
      - [1.5, 2.885640646055102]
      - [2.3, 2.885640646055102]
      - [3.1, 2.885640646055102]
      - [3.9000000000000004, 2.885640646055102]
      - [4.7, 2.885640646055102]
      - [1.9, 3.578460969082653]
      - [2.7, 3.578460969082653]
      - [3.5, 3.578460969082653]
      - [4.300000000000001, 3.578460969082653]
      - [5.1, 3.578460969082653]
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3, epsilon: 1.0e-9, grid_resolution: 0.1}
dynamics: {model: integrator}
episode: {max_steps: 900, goal_radius: 3.0}
