"""Ray backend of the benchmark: every episode is a Ray task running :func:`baselines.benchmark.run_one`.

Needs the ``distributed`` extra (``pip install -e .[distributed]``); ray is imported lazily, so
the rest of the package works without it.

* ``ray.init(address=address)`` joins a running cluster; without an address a local Ray is
  started with ``num_cpus`` CPUs (default ``os.cpu_count()``), no dashboard and worker logs not
  forwarded.  If Ray is already initialised (a test fixture, a notebook) it is reused and left
  running; a Ray started here is shut down at the end.
* Each task is retried once (``max_retries=1``, ``retry_exceptions=True``: worker crashes and
  Python exceptions).  A task that fails twice becomes ``{"failed": True, "error": "..."}`` in
  the results; the other episodes are kept.
* Results are gathered with ``ray.wait`` in completion order (``progress()`` after each) and
  returned in job order.  Ctrl-C cancels the outstanding tasks and raises
  :class:`RayInterrupted`, whose ``results`` hold the finished episodes (``None`` for the rest).
"""

from __future__ import annotations

import os

from voroflock_env.errors import ConfigError

__all__ = ["RAY_MISSING", "RayUnavailableError", "RayInterrupted", "import_ray", "run_episodes_ray"]

RAY_MISSING = "install the distributed extra: pip install -e .[distributed]"


class RayUnavailableError(ConfigError):
    """``--backend ray`` without ray installed."""


class RayInterrupted(KeyboardInterrupt):
    """Ctrl-C while gathering; ``results`` is aligned with the jobs, ``None`` where unfinished."""

    def __init__(self, results):
        super().__init__("ray benchmark interrupted")
        self.results = results


def import_ray():
    """The ``ray`` module, or RayUnavailableError with the install hint."""
    try:
        import ray
    except ImportError as exc:
        if exc.name == "ray":
            raise RayUnavailableError(RAY_MISSING) from None
        raise
    return ray


def _error_text(exc) -> str:
    cause = getattr(exc, "cause", None)  # RayTaskError: the original exception
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[-1] if text else ''}"


def run_episodes_ray(jobs, address=None, num_cpus=None, progress=None) -> list:
    """Run ``run_one(*job)`` for every job as a Ray task; the results in job order.

    ``jobs`` are tuples of :func:`baselines.benchmark.run_one`'s positional arguments.
    """
    ray = import_ray()
    from .benchmark import run_one

    jobs = list(jobs)
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=int(num_cpus or os.cpu_count() or 1), include_dashboard=False, log_to_driver=False)
        started = True
    results: list = [None] * len(jobs)
    try:
        task = ray.remote(max_retries=1, retry_exceptions=True)(run_one)
        index = {}
        for i, job in enumerate(jobs):
            index[task.remote(*job)] = i
        pending = list(index)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        results[index[ref]] = ray.get(ref)
                    except KeyboardInterrupt:
                        raise
                    except Exception as exc:  # noqa: BLE001  (failed twice: keep the others)
                        results[index[ref]] = {"failed": True, "error": _error_text(exc)}
                    if progress is not None:
                        progress()
        except KeyboardInterrupt:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001
                    pass
            raise RayInterrupted(results) from None
    finally:
        if started:
            ray.shutdown()
    return results
