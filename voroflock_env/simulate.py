"""A minimal integrator loop, p(k+1) = p(k) + u(k), driven by the coordination algorithm.

This is the paper's Section V.A set-up without any environment around it: it is what the figure
scripts and the algorithm tests use.  The PettingZoo environment adds observations, rewards,
episodes and collision handling on top of the same controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller import ControllerParams, flock_step, validate_positions

__all__ = ["Rollout", "simulate"]


@dataclass(frozen=True)
class Rollout:
    """A trajectory of the flock.

    Attributes
    ----------
    positions : (T+1, N, 2) float array
        Positions (m) at every step, the start included.
    feasible : (T, N) bool array
        Whether problem (3) was feasible for each vehicle at each step.
    f : (T+1, N) float array
        Navigation function (m) along the trajectory.
    settled_at : int or None
        Step at which the stopping rule fired (None: the step limit ended the run).
    """

    positions: np.ndarray
    feasible: np.ndarray
    f: np.ndarray
    settled_at: int | None

    @property
    def steps(self) -> int:
        return len(self.positions) - 1


def simulate(
    positions,
    nav,
    params: ControllerParams,
    max_steps: int,
    *,
    settle_tolerance: float = 1e-4,
    settle_steps: int = 10,
    callback=None,
) -> Rollout:
    """Run the algorithm for up to ``max_steps`` synchronous updates.

    Stopping rule (ε at machine precision makes vehicles creep forever, see
    :mod:`voroflock_env.controller`): the run ends when every vehicle moved less than
    ``settle_tolerance`` (m) in each of the last ``settle_steps`` steps.

    Parameters
    ----------
    positions : (N, 2) array_like
        Start positions (m).
    callback : callable, optional
        ``callback(step, FlockStep)`` after every update (for progress bars, overlays).
    """
    p = validate_positions(positions, nav, params.radius)
    traj = [p]
    feas = []
    fvals = [nav.value(p)]
    quiet = 0
    settled = None
    for k in range(max_steps):
        out = flock_step(p, nav, params, validate=False)
        if callback is not None:
            callback(k, out)
        moved = np.linalg.norm(out.steps, axis=1).max(initial=0.0)
        p = out.next_positions
        traj.append(p)
        feas.append(out.feasible)
        fvals.append(out.f_after)
        quiet = quiet + 1 if moved < settle_tolerance else 0
        if quiet >= settle_steps:
            settled = k + 1
            break
    return Rollout(
        positions=np.asarray(traj),
        feasible=np.asarray(feas).reshape(-1, len(p)),
        f=np.asarray(fvals),
        settled_at=settled,
    )
