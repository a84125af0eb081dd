"""Statistics over episodes: mean, std and a 95 % t-interval of every metric."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["aggregate"]


def _t_quantile(df: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, df))


def aggregate(episodes: list[dict]) -> dict:
    """Mean, std and 95 % t-interval of every numeric metric over episodes.

    Booleans count as 0/1 (``gathered`` becomes the success rate); a metric that is None in some
    episodes (``steps_to_gather`` of an episode that did not gather) is aggregated over the
    episodes where it is defined, and ``n`` says how many.  Nested metrics (a dict such as
    ``stalls_by_cause``, whose counts are also flat ``stalls_<cause>`` keys) are left out.
    """
    keys = [k for k in episodes[0] if k not in ("seed", "interrupted")] if episodes else []
    keys = [k for k in keys if not any(isinstance(e.get(k), dict) for e in episodes)]
    out = {}
    for k in keys:
        vals = [e.get(k) for e in episodes]
        vals = [float(v) for v in vals if isinstance(v, (int, float, bool, np.integer, np.floating)) and v is not None]
        vals = [v for v in vals if math.isfinite(v)]
        if not vals:
            out[k] = {"mean": None, "std": None, "ci95": None, "n": 0}
            continue
        arr = np.asarray(vals)
        mean = float(arr.mean())
        std = float(arr.std(ddof=1)) if len(arr) > 1 else 0.0
        half = _t_quantile(len(arr) - 1) * std / math.sqrt(len(arr)) if len(arr) > 1 else 0.0
        out[k] = {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "n": len(arr)}
    return out
