"""A safety filter for any policy: the paper's safe sets as an action filter.

``SafetyFilter(env, mode="safe")`` wraps a voroflock ParallelEnv.  Before every step it turns
each vehicle's action into the target it proposes — integrators: ``p_i + u_max·a``; cars in
waypoint mode: the waypoint, the same formula — and, when that target lies outside
W_i ∩ B_{u_max}(p_i), replaces it by the nearest point of that set (W_i exactly as the
controller builds it: Voronoi cell with mirror neighbours, bisectors moved by the vehicle
radius, visibility among the motion obstacle, disc of radius R/2 − r).  Actions already inside
pass unchanged, bit for bit.

``mode="safe+progress"`` also enforces the descent constraint of eq. (3),
f(q) < f(p_i) − ε, taking the feasible point nearest the proposal, or standing still when none
exists (the paper's Remark 3.3).

``mode="safe+reachable"`` (cars in waypoint mode) also asks that the car can *drive* to the point
this period: a point of W_i the low-level planner has no manoeuvre for (beside or behind the
car, or too far around a turn) makes the car brake and stand.  The filtered point is then the
proposal if the env's own planner reaches it (same oracle, margin, period and moving state), else
the nearest reachable point of a polar grid of W_i ∩ B_{u_max}(p_i), else p_i
(:func:`voroflock_env.dynamics.car_step.reachable_points`).  Since the env plans the same point
with the same planner, a car the filter found a point for never brakes.  On integrators every
point of W_i is reachable: the mode is ``safe``.

Guarantee (integrator dynamics): the W_i are pairwise at least 2r apart, free of obstacles and
star-shaped about p_i, so every filtered move — a segment inside its own W_i — is collision
free at every instant: zero collisions whatever the policy does (Prop. 4.1 for any policy).
With cars the low-level controller must still track the waypoint; what that costs is measured
(``voroflock gap``, the benchmark), not promised.  Car actuator mode has no position target to
filter and is rejected.

:func:`descent_guard` is the stricter rule a learned residual can be held to: a vehicle keeps a
proposal only where it descends (projected onto W_i ∩ B_{u_max}(p_i) ∩ {f < f(p_i) − ε}) and, for
cars, the planner reaches it this period; elsewhere it takes a fallback (the analytic step's
own target), so the policy chooses among the moves eq. (3) allows and never stands where the
analytic step would move.

``info[agent]`` gains ``filter_changed`` (bool) and ``filter_correction`` (m, distance between
the proposed and the filtered target), at reset (False, 0.0) and at every step.  Actions are
checked by the env's rules (:mod:`voroflock_env.actions`) before they are filtered.  The wrapper keeps the env's spaces, so learning code
runs unchanged inside it.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .actions import actions_to_array, clip_to_unit_disc
from .controller import compute_safe_sets, nearest_safe_points
from .errors import ConfigError

__all__ = ["SafetyFilter", "FILTER_MODES", "descent_guard"]

FILTER_MODES = ("safe", "safe+progress", "safe+reachable")


class SafetyFilter(BaseParallelWrapper):
    """Keep every action of any policy inside the safe set W_i (see the module docstring).

    Parameters
    ----------
    env : ParallelEnv
        A voroflock env (possibly wrapped).
    mode : {"safe", "safe+progress"}
    """

    def __init__(self, env, mode: str = "safe") -> None:
        super().__init__(env)
        if mode not in FILTER_MODES:
            raise ConfigError(f"SafetyFilter mode: expected one of {', '.join(FILTER_MODES)}, got {mode!r}")
        base = env.unwrapped
        dyn = base.scenario.dynamics
        if dyn.model == "car" and dyn.action != "waypoint":
            raise ConfigError(
                "SafetyFilter: car dynamics in actuator mode have no position target to filter; "
                "use dynamics.action: waypoint"
            )
        self.mode = mode
        self.last_changed = None
        self.last_correction = None

    def filter_actions(self, actions: dict) -> tuple[dict, np.ndarray, np.ndarray]:
        """The filtered actions, and per vehicle (indexed like ``possible_agents``) whether the
        filter changed the action and by how much (m)."""
        base = self.env.unwrapped
        params = base.controller_params
        p = base.positions
        index = base._index
        # the env's own rules (unknown agents, non-float or non-finite actions raise ActionError);
        # a live agent left out is the env's to refuse, at its step
        a, given = actions_to_array(actions, base.possible_agents, index, base.agents, require_all=False)
        a = clip_to_unit_disc(a)  # the env's own clipping
        proposals = p + params.u_max * a
        safe = compute_safe_sets(p, base.navigation_function, params)
        q, changed, _ = nearest_safe_points(
            safe, proposals, base.navigation_function, params, descent=self.mode == "safe+progress"
        )
        dyn = base.scenario.dynamics
        if self.mode == "safe+reachable" and dyn.model == "car":
            q = self._reachable(base, safe, q, proposals)
            changed = np.any(q != proposals, axis=1)
        changed &= given
        correction = np.where(changed, np.linalg.norm(q - proposals, axis=1), 0.0)
        out = {}
        for agent, act in actions.items():
            i = index[agent]
            # unchanged actions pass through untouched (same object, same dtype)
            out[agent] = (q[i] - p[i]) / params.u_max if changed[i] else act
        return out, changed, correction

    @staticmethod
    def _reachable(base, safe, points, proposals):
        """The reachable point nearest each of ``points`` (in W_i; ``proposals`` the unfiltered
        targets): see ``safe+reachable``."""
        from .dynamics.car_planner import plan_manoeuvres
        from .dynamics.car_step import reachable_points
        from .dynamics.fleet import braking_room_oracle, safe_set_oracle

        nav, params = base.navigation_function, base.controller_params
        dyn = base.scenario.dynamics
        p = base.positions
        poses = np.concatenate([p, base.headings[:, None]], axis=1)
        room = braking_room_oracle(safe, params) if dyn.motion == "flow" else None
        inside = safe_set_oracle(safe, nav, params)
        q, got = reachable_points(safe, points, poses, base.speeds, base.steering, inside, nav, params, dyn.car,
                                  braking_room=room)
        # The env plans p + u_max·a for the action this filter sends, a = (q − p)/u_max where q
        # moved: the same point up to rounding.  Plan exactly that point once more, so that a
        # car given a reachable point never brakes; the rare one the rounding tips over stands.
        kept = np.all(q == proposals, axis=1)
        sent = np.where(kept[:, None], proposals,
                        p + params.u_max * clip_to_unit_disc((q - p) / params.u_max))
        plans = plan_manoeuvres(poses, base.speeds, sent, inside, dyn.car, steering=base.steering, braking_room=room)
        tipped = got & ~plans.feasible
        q[tipped] = p[tipped]
        return q

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        for info in infos.values():  # the same info keys at reset as at every step
            info["filter_changed"] = False
            info["filter_correction"] = 0.0
        return obs, infos

    def step(self, actions: dict):
        filtered, changed, correction = self.filter_actions(actions)
        self.last_changed, self.last_correction = changed, correction
        obs, rew, term, trunc, infos = self.env.step(filtered)
        index = self.env.unwrapped._index
        for agent, info in infos.items():
            i = index[agent]
            info["filter_changed"] = bool(changed[i])
            info["filter_correction"] = float(correction[i])
        return obs, rew, term, trunc, infos


def descent_guard(env, actions, fallback, safe=None):
    """Each action whose target descends and (cars) is reachable this period, else the fallback.

    Parameters
    ----------
    env : a voroflock ParallelEnv (or a wrapper of one), after reset
    actions, fallback : (N, 2) float arrays
        Proposed actions (target p_i + u_max·a_i, norm clipped to 1 as the env does) and the
        actions to take where a proposal fails, indexed like ``possible_agents``.
    safe : SafeSets, optional
        The W_i of the env's current positions and controller parameters if the caller has them
        already (the base policy's step); computed here otherwise.

    Returns
    -------
    out : (N, 2) float array
        The proposal where its target q — the action's own target if it lies in
        W_i ∩ B_{u_max}(p_i) and f(q) < f(p_i) − ε (the row passes unchanged, bit for bit), else
        the nearest such point (:func:`~voroflock_env.controller.nearest_safe_points` with the
        descent constraint), as ``(q − p_i) / u_max`` — exists and, for cars in waypoint mode,
        the env's planner finds a manoeuvre to the point the env will plan for it inside W_i this
        period; the ``fallback`` row, unchanged, elsewhere.
    kept : (N,) bool array
        Where the proposal (or its projection) was taken.
    """
    base = env.unwrapped
    params, nav = base.controller_params, base.navigation_function
    p = base.positions
    a = clip_to_unit_disc(np.asarray(actions, dtype=float).reshape(p.shape))
    fallback = np.asarray(fallback, dtype=float).reshape(p.shape)
    if safe is None:
        safe = compute_safe_sets(p, nav, params)
    q, changed, descends = nearest_safe_points(safe, p + params.u_max * a, nav, params, descent=True)
    out = np.where(changed[:, None], clip_to_unit_disc((q - p) / params.u_max), a)
    kept = descends & np.any(out != 0.0, axis=1)
    dyn = base.scenario.dynamics
    if dyn.model == "car" and kept.any():
        from .dynamics.car_planner import plan_manoeuvres
        from .dynamics.fleet import braking_room_oracle, safe_set_oracle

        rows = np.flatnonzero(kept)  # only the proposals still in the running are planned
        poses = np.concatenate([p, base.headings[:, None]], axis=1)[rows]
        inside = safe_set_oracle(safe, nav, params)
        room = braking_room_oracle(safe, params) if dyn.motion == "flow" else None
        plans = plan_manoeuvres(poses, base.speeds[rows], p[rows] + params.u_max * out[rows],
                                lambda r, pts: inside(rows[np.asarray(r, dtype=np.intp)], pts), dyn.car,
                                steering=base.steering[rows],
                                braking_room=None if room is None else
                                (lambda r, pts: room(rows[np.asarray(r, dtype=np.intp)], pts)))
        kept[rows] = plans.feasible
    return np.where(kept[:, None], out, fallback), kept
