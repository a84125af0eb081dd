# Procedural: a new 24 m x 24 m map at every reset, from a mix of map families
# (voroflock_env/scenario/families.py): scattered obstacles, a wall with 1-3 gaps, a corridor
# through a deep barrier, a U- or C-trap facing the start, a forest, or a barrier plus a forest.
# The start region lies on one side and the goal on the other (one of the square's 8
# symmetries).  The training mix of issue 16; `heldout-<family>` are the evaluation maps.
name: families
description: "Procedural map families (scatter, gaps, corridor, trap, forest, mixed) on 24 m x 24 m"
procedural:
  size: 24.0
  obstacles: 5
  obstacle_size: [1.0, 2.5]
  families: {scatter: 1, gaps: 1, corridor: 1, trap: 1, forest: 1, mixed: 1}
vehicles:
  count: 10
  radius: 0.1
  start: {spacing: 0.6}
controller: {d: 1.0, R: 3.0, k: 1.0, u_max: 0.3}
dynamics: {model: integrator}
episode: {max_steps: 1000, goal_radius: 3.0}
