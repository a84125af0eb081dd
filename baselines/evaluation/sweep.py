"""Blocks of episodes, played locally or as Ray tasks, with partial outputs kept: the one place
that knows what happens on Ctrl-C, on an error and when a block finishes.

A sweep is a list of blocks (a benchmark's (policy, scenario) pair, an evaluated scenario),
each a list of :class:`EpisodeJob`.  The caller gives two functions:

* ``build(results, finished, cut)`` -> the caller's report from what has come back:
  ``results[b][e]`` is an :class:`~baselines.evaluation.episode.EpisodeRecord`, a
  :class:`~baselines.distributed.TaskFailure` (Ray: failed twice) or ``None`` (not back yet);
  ``finished`` is the set of blocks with every result in; ``cut`` (empty unless interrupted) the
  blocks that had started but not finished when Ctrl-C came, to be reported as interrupted.
  A block has started once the local loop entered it, or once one of its Ray tasks came back.
* ``write(report, final)``: writes the outputs (``final``: the last write, e.g. with plots).

:func:`run_sweep` writes after every finished block (``final=False``), at the end
(``final=True``) and after Ctrl-C (``final=True``, then :class:`SweepInterrupted`); on any
other error it writes the finished blocks if there are any, never masking the error.  An
episode cut by Ctrl-C is dropped; the finished ones are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

from voroflock_env.environment import parallel_env

from ..distributed import TaskFailure, run_tasks
from ..policies.registry import parse_policy
from .episode import run_one

__all__ = ["EpisodeJob", "SweepInterrupted", "run_sweep", "block_outcome"]


@dataclass(frozen=True)
class EpisodeJob:
    """One episode of a sweep: a loaded scenario, a policy spec, an env seed."""

    scenario: object
    policy: str
    env_seed: int
    sample: bool = False

    def args(self) -> tuple:
        """The positional arguments of :func:`~baselines.evaluation.episode.run_one`."""
        return (self.scenario, self.policy, self.env_seed, None, None, self.sample)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; ``report`` is what ``build`` made of it, already written."""

    def __init__(self, report):
        super().__init__("sweep interrupted")
        self.report = report


def block_outcome(block, results_b) -> tuple[list, list]:
    """``(done, failed)`` of one block: ``done`` the (episode index, EpisodeRecord) that came
    back, ``failed`` one ``{"failed": True, "error", "seed", "episode"}`` per job that failed twice."""
    done, failed = [], []
    for e, (job, r) in enumerate(zip(block, results_b)):
        if isinstance(r, TaskFailure):
            failed.append({"failed": True, "error": r.error, "seed": job.env_seed, "episode": e})
        elif r is not None:
            done.append((e, r))
    return done, failed


def run_sweep(blocks, build, write, backend: str = "local", address=None, num_cpus=None, progress=None,
              policies: dict | None = None):
    """Play every job of every block; returns ``build(results, finished, set())`` (written).

    Parameters
    ----------
    blocks : list of list of EpisodeJob
        The jobs of a block share scenario and policy spec (the local backend builds the env
        and the policy once per block).
    build, write : callable
        See the module docstring.
    backend : {"local", "ray"}
        ``"ray"``: every job a Ray task (:func:`baselines.distributed.run_tasks`).
    address, num_cpus : optional
        Ray cluster to join, or the CPUs of a local Ray.
    progress : callable, optional
        ``progress()`` after every finished episode (with Ray, failed ones too).
    policies : dict, optional
        Policy instances by spec label to reuse locally (made once, before anything runs);
        a missing label is made per block with the block's first env seed.

    Raises
    ------
    SweepInterrupted
        On Ctrl-C, after writing ``build(results, finished, cut)``.
    """
    results = [[None] * len(block) for block in blocks]
    finished: set[int] = set()
    started: set[int] = set()

    def block_done(b):
        finished.add(b)
        write(build(results, finished, set()), False)

    tick = progress if progress is not None else (lambda: None)
    try:
        if backend == "ray":
            _run_ray(blocks, results, started, block_done, tick, address, num_cpus)
        else:
            _run_local(blocks, results, started, block_done, tick, policies or {})
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM (io.Terminated), RayInterrupted
        report = build(results, finished, started - finished)
        write(report, True)
        raise SweepInterrupted(report) from None
    except Exception:
        if finished:  # an error is on its way up: keep the finished blocks, never mask the error
            try:
                write(build(results, finished, set()), False)
            except Exception:  # noqa: BLE001
                pass
        raise
    report = build(results, finished, set())
    write(report, True)
    return report


def _run_local(blocks, results, started, block_done, tick, policies):
    for b, block in enumerate(blocks):
        started.add(b)
        if not block:
            block_done(b)
            continue
        first = block[0]
        spec = parse_policy(first.policy)
        env = spec.wrap_env(parallel_env(first.scenario))
        policy = policies.get(spec.label) or spec.make(seed=first.env_seed)
        for e, job in enumerate(block):
            results[b][e] = run_one(job.scenario, job.policy, job.env_seed, sample=job.sample, env=env,
                                    policy=policy)
            tick()
        block_done(b)


def _run_ray(blocks, results, started, block_done, tick, address, num_cpus):
    where = [(b, e) for b, block in enumerate(blocks) for e in range(len(block))]
    left = [len(block) for block in blocks]
    for b, n in enumerate(left):
        if n == 0:
            started.add(b)
            block_done(b)

    def on_result(i, result):
        b, e = where[i]
        started.add(b)
        results[b][e] = result
        left[b] -= 1
        if left[b] == 0:
            block_done(b)

    # Ctrl-C: run_tasks cancels the rest and raises RayInterrupted, a KeyboardInterrupt
    run_tasks(run_one, [job.args() for block in blocks for job in block], address=address, num_cpus=num_cpus,
              progress=tick, on_result=on_result)
