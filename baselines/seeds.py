"""The env-seed ranges, so that training, demonstrations, evaluation and the benchmark never
share an episode.

==========================  ===========================  ==========================================
range                       used by                      rule
==========================  ===========================  ==========================================
``[0, BENCHMARK_OFFSET)``   training env copies,         copy ``c`` starts from ``seed + c``; demos
                            ``voroflock demos``          episode ``e`` from ``seed + e``
``BENCHMARK_OFFSET + s``    ``voroflock benchmark``      episode ``e``: ``BENCHMARK_OFFSET + seed + e``
``TRAIN_EVAL_OFFSET + e``   evaluation during training   the same episodes at every evaluation
==========================  ===========================  ==========================================

``voroflock evaluate`` takes the user's seeds as they are (episode ``e`` from ``seed + e``).
"""

from __future__ import annotations

from voroflock_env.errors import ConfigError

__all__ = ["BENCHMARK_OFFSET", "TRAIN_EVAL_OFFSET", "benchmark_seeds", "check_below_benchmark"]

#: Benchmark env seeds are ``>= BENCHMARK_OFFSET``; training and demonstration seeds stay below it.
BENCHMARK_OFFSET = 1_000_000
#: Evaluation episode ``e`` during training is played from env seed ``TRAIN_EVAL_OFFSET + e``.
TRAIN_EVAL_OFFSET = 2_000_000


def benchmark_seeds(seed: int, episodes: int) -> list[int]:
    """The env seeds of benchmark episodes 0..episodes-1: ``BENCHMARK_OFFSET + seed + e``."""
    return [BENCHMARK_OFFSET + int(seed) + e for e in range(int(episodes))]


def check_below_benchmark(what: str, first: int, count: int) -> None:
    """ConfigError unless seeds ``first .. first + count - 1`` all lie below the benchmark's."""
    if first + count > BENCHMARK_OFFSET:
        raise ConfigError(f"{what}: expected env seeds below {BENCHMARK_OFFSET} (the benchmark's), "
                          f"got {first}..{first + count - 1}")
