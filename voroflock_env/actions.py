"""The one action rule of the env: an action is two finite floats, clipped to the unit disc.

Every place that turns an action into a move (the env, the safety filter, the car fleet) or
adds two actions (a residual on the Voronoi policy, Olfati-Saber's speed limit) clips with
:func:`clip_to_unit_disc`, so a number means the same everywhere; the env and the filter read
the action dict of ``step()`` with :func:`actions_to_array`, which rejects what is not an action.

The rules of ``step(actions)`` (the env card repeats them):

* ``actions`` is a mapping from agent name to action; a name that is not an agent of the env
  (``vehicle_999``, a typo ``Vehicle_0``) is an :class:`ActionError`.
* every live agent (``env.agents``) has an action; a missing one (or ``None``) is an
  :class:`ActionError` (a whole flock must not stand still through a typo: zeros stand still).
  Actions of agents that are no longer live (crashed cars) are ignored.
* an action is 2 real floating-point numbers (any float dtype, any shape of size 2); ints,
  bools, complex numbers, strings and objects are an :class:`ActionError`, and so are NaN and
  ±inf (a policy that emits them has diverged: standing still would hide it).
* a finite action of norm above 1 is scaled back to norm 1, overflow-safe: ``[1e300, 1e300]``
  is the unit vector along the diagonal, not zero.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .errors import VoroflockError

__all__ = ["ActionError", "clip_to_unit_disc", "actions_to_array"]


class ActionError(VoroflockError, ValueError):
    """An action passed to ``step()`` is not an action of the env; the message names the agent."""


def clip_to_unit_disc(a) -> np.ndarray:
    """Rows of ``a`` (shape (..., 2)) with norm above 1 scaled back to norm 1, as float64.

    Rows inside the disc are returned unchanged (bit for bit).  Finite rows too large for their
    norm to be represented (above ~1e154) are first scaled by their largest component, so they
    clip to the right unit vector.
    """
    a = np.asarray(a, dtype=np.float64)
    with np.errstate(over="ignore"):
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
    overflow = np.isinf(norm) & np.isfinite(a).all(axis=-1, keepdims=True)
    if overflow.any():
        scale = np.where(overflow, np.max(np.abs(a), axis=-1, keepdims=True), 1.0)
        a = a / scale
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(norm > 1.0, a / np.maximum(norm, 1e-300), a)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _one_action(agent, value) -> np.ndarray:
    """``value`` as a (2,) float64 array, or ActionError naming ``agent``."""
    try:
        x = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything numpy cannot read is not an action
        raise ActionError(f"step(): {agent}: action {_short(value)}: expected 2 floats") from None
    if x.dtype.kind != "f":
        raise ActionError(f"step(): {agent}: action {_short(value)}: expected 2 floats (the action space is "
                          f"Box(-1, 1, (2,), float32)), got dtype {x.dtype}")
    if x.size != 2:
        raise ActionError(f"step(): {agent}: action {_short(value)}: expected 2 floats, got shape {x.shape}")
    x = x.astype(np.float64).reshape(2)
    if not np.isfinite(x).all():
        raise ActionError(f"step(): {agent}: action {_short(value)}: expected finite numbers (NaN or inf: "
                          "a diverged policy?)")
    return x


def actions_to_array(actions, agents, index: Mapping, live, require_all: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The action dict of ``step()`` as an (N, 2) float64 array, checked (module docstring).

    Parameters
    ----------
    actions : mapping
        Agent name -> action.
    agents : sequence of str
        All agents of the env (``possible_agents``), N of them.
    index : mapping
        Agent name -> row.
    live : sequence of str
        The agents that act this step (``env.agents``).
    require_all : bool
        A live agent without an action is an error (the env); False: it is left out (``given``
        False), for callers that act for part of the flock (the safety filter's
        ``filter_actions``).

    Returns
    -------
    a : (N, 2) float64 array
        The actions (not clipped); zero rows for agents that are not live.
    given : (N,) bool array
        Rows of live agents.

    Raises
    ------
    ActionError
        Not a mapping, an unknown agent, a live agent without an action, a non-float,
        wrongly sized or non-finite action.
    """
    if not isinstance(actions, Mapping):
        raise ActionError(f"step(): expected a dict of agent name -> action, got {type(actions).__name__}")
    n = len(agents)
    unknown = [k for k in actions if k not in index]
    if unknown:
        names = ", ".join(_short(k) for k in unknown[:5]) + (" ..." if len(unknown) > 5 else "")
        raise ActionError(f"step(): unknown agent(s) {names}; the agents are {agents[0]} ... {agents[-1]}"
                          if n else f"step(): unknown agent(s) {names}; the env has no agents")
    if not require_all:
        live = [a for a in live if a in actions]
    missing = [a for a in live if actions.get(a) is None]
    if missing:
        names = ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else "")
        raise ActionError(f"step(): no action for live agent(s) {names}: every agent in env.agents acts at "
                          "every step (zeros stand still)")
    rows = np.fromiter((index[a] for a in live), dtype=np.intp, count=len(live))
    given = np.zeros(n, dtype=bool)
    given[rows] = True
    out = np.zeros((n, 2))
    if not len(rows):
        return out, given
    values = [actions[a] for a in live]
    # the hot path: float arrays of size 2 (what every policy and RL library passes) are stacked
    # as they are; anything else is read and checked one by one (ints would upcast silently)
    if all(type(v) is np.ndarray and v.dtype.kind == "f" and v.size == 2 for v in values):
        arr = np.stack(values).reshape(len(values), 2)
        if np.isfinite(arr).all():
            out[rows] = arr
            return out, given
    for a, i, v in zip(live, rows, values):
        out[i] = _one_action(a, v)
    return out, given
