# Fig. 4 of the paper: 20 vehicles in an open field.  The start is docs/make_paper_figures.py's
# hexagonal patch hex_patch(2.0, 2, (40, 8)) (19 vehicles) plus a 20th below-right of its
# right-most vehicle, without the script's noise.
name: paper-fig4
description: "Paper Fig. 4: 20 vehicles in an open 50 m x 50 m field, goal in the upper left"
map:
  bounds: [0.0, 0.0, 50.0, 50.0]
  goal: [4.0, 46.0]
  obstacles: []
vehicles:
  count: 20
  radius: 0.1
  start:
    positions:
      - [36.0, 8.0]
      - [37.0, 9.732050807568877]
      - [38.0, 11.464101615137753]
      - [37.0, 6.267949192431123]
      - [38.0, 8.0]
      - [39.0, 9.732050807568877]
      - [40.0, 11.464101615137753]
      - [38.0, 4.535898384862246]
      - [39.0, 6.267949192431123]
      - [40.0, 8.0]
      - [41.0, 9.732050807568877]
      - [42.0, 11.464101615137753]
      - [40.0, 4.535898384862246]
      - [41.0, 6.267949192431123]
      - [42.0, 8.0]
      - [43.0, 9.732050807568877]
      - [42.0, 4.535898384862246]
      - [43.0, 6.267949192431123]
      - [44.0, 8.0]
      - [45.0, 6.267949192431123]
controller: {d: 2.0, R: 3.0, k: 1.0, u_max: 0.5, epsilon: 1.0e-9, grid_resolution: 0.1}
dynamics: {model: integrator}
episode: {max_steps: 600, goal_radius: 6.0}
