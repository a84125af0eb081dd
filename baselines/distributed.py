"""Ray: start or join a cluster and run a function over many jobs as tasks.

A leaf of the house: it knows nothing of episodes, policies or outputs.  The evaluation layer
hands it its episode function (``voroflock benchmark`` / ``evaluate --backend ray``: every
episode a task), the RLlib trainer uses :func:`init_ray`.

Needs the ``distributed`` extra (``pip install -e .[distributed]``); ray is imported lazily, so
the rest of the package works without it.

Starting or joining Ray
-----------------------
* ``address`` given (or ``RAY_ADDRESS`` set): ``ray.init(address=...)`` joins a running cluster.
  The driver's own ``voroflock_env`` and ``baselines`` packages are shipped to it
  (``runtime_env={"py_modules": [<voroflock_env folder>, <baselines folder>]}``, an editable
  install included), so the tasks run the driver's code, not whatever version the nodes have.
  Only these two packages travel: **every node of the cluster must have the third-party
  dependencies installed** (numpy, scipy, shapely, pettingzoo, ... and the same Python and Ray
  versions as the driver; ``pip install -e .[distributed]`` on each node does it), and files
  named in a policy spec (``ppo:PATH``) must exist at the same path on the nodes.  A cluster
  with token authentication also needs its token in the driver's environment
  (``RAY_AUTH_MODE=token`` and ``RAY_AUTH_TOKEN``, Ray's own rules).  ``ship_code=False`` turns
  the shipping off (the nodes then import their installed copy).
* no address: a local Ray with ``num_cpus`` CPUs (default ``os.cpu_count()``), no dashboard and
  worker logs not forwarded.  Its workers run this interpreter in this environment, plus the
  driver's working directory and script folder, so they import the driver's files already; the
  packages are shipped only if they would not (e.g. a script that put the repository on
  ``sys.path`` itself, run from another folder).
* Ray already initialised (a test fixture, a notebook): reused as it is and left running; a Ray
  started here is shut down at the end.

Tasks and results
-----------------
* Each task is retried once (``max_retries=1``, ``retry_exceptions=True``: worker crashes and
  Python exceptions).  A task that fails twice becomes a :class:`TaskFailure` in the results;
  the other jobs are kept.
* Results are gathered with ``ray.wait`` in completion order (``on_result(index, result)`` then
  ``progress()`` after each, so callers can write partial outputs) and returned in job order.
  Ctrl-C cancels the outstanding tasks and raises :class:`RayInterrupted`, whose ``results`` hold
  the finished episodes (``None`` for the rest); any other error cancels them and propagates.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from voroflock_env.errors import ConfigError

__all__ = ["RAY_MISSING", "RayUnavailableError", "RayJoinError", "RayInterrupted", "TaskFailure", "import_ray",
           "init_ray", "code_runtime_env", "run_tasks"]

RAY_MISSING = "install the distributed extra: pip install -e .[distributed]"

#: The packages whose driver-side copy runs on the workers.
SHIPPED_PACKAGES = ("voroflock_env", "baselines")
# not worth uploading: byte code is rebuilt on the node, and training checkpoints (git-ignored,
# possibly large) are never read by an episode
_SHIP_EXCLUDES = ["__pycache__", "*.pyc", "checkpoints/"]


class RayUnavailableError(ConfigError):
    """``--backend ray`` without ray installed."""


class RayJoinError(ConfigError):
    """``ray.init(address=...)`` failed: no cluster there, a wrong token, a version mismatch."""


class RayInterrupted(KeyboardInterrupt):
    """Ctrl-C while gathering; ``results`` is aligned with the jobs, ``None`` where unfinished."""

    def __init__(self, results):
        super().__init__("ray run interrupted")
        self.results = results


@dataclass(frozen=True)
class TaskFailure:
    """A job whose task failed twice (a worker crash or an exception): ``"Type: message"``."""

    error: str


def import_ray():
    """The ``ray`` module, or RayUnavailableError with the install hint."""
    try:
        import ray
    except ImportError as exc:
        if exc.name == "ray":
            raise RayUnavailableError(RAY_MISSING) from None
        raise
    return ray


def _package_dirs() -> list[str]:
    import importlib

    return [str(Path(importlib.import_module(name).__file__).resolve().parent) for name in SHIPPED_PACKAGES]


def code_runtime_env() -> dict:
    """``{"py_modules": [...], "excludes": [...]}``: the driver's package folders, for ``ray.init``."""
    return {"py_modules": _package_dirs(), "excludes": list(_SHIP_EXCLUDES)}


def _local_workers_import_driver_code() -> bool:
    """Whether the workers of a local Ray would import :data:`SHIPPED_PACKAGES` from this driver's files.

    They run ``sys.executable`` with this environment and rebuild ``sys.path`` at start-up, and
    Ray prepends the driver's script folder (when on ``sys.path``) and working directory; a
    folder the driver added to ``sys.path`` at run time is missing there.  A child interpreter
    set up the same way says where it finds the packages (``find_spec`` does not import them).
    Any failure of the probe counts as "no" (then the code is shipped, which always works).
    """
    extra = []
    script_dir = os.path.dirname(os.path.realpath(sys.argv[0])) if sys.argv and sys.argv[0] else ""
    if script_dir and script_dir in sys.path:
        extra.append(script_dir)
    extra.append(os.path.abspath(os.curdir))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(extra + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    probe = ("import importlib.util, sys\n"
             "for name in sys.argv[1:]:\n"
             "    spec = importlib.util.find_spec(name)\n"
             "    print(spec.origin if spec is not None and spec.origin else '')\n")
    try:
        r = subprocess.run([sys.executable, "-c", probe, *SHIPPED_PACKAGES], env=env, capture_output=True,
                           text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return False
    found = r.stdout.splitlines()
    if r.returncode != 0 or len(found) != len(SHIPPED_PACKAGES):
        return False
    mine = [os.path.join(d, "__init__.py") for d in _package_dirs()]
    return all(f and os.path.realpath(f) == m for f, m in zip(found, mine))


def _last_line(exc: BaseException) -> str:
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    text = lines[-1] if lines else type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def init_ray(address=None, num_cpus=None, ship_code=True) -> bool:
    """Start a local Ray or join ``address`` (default ``RAY_ADDRESS``), with the code-shipping
    runtime_env where needed (module docstring); an initialised Ray is reused as it is.

    Returns True if this call started or joined Ray (the caller shuts it down), False if Ray was
    already initialised.  Raises RayUnavailableError without ray, RayJoinError (one line) if the
    cluster cannot be joined.
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    _init_ray(ray, address, num_cpus, ship_code)
    return True


def _init_ray(ray, address, num_cpus, ship_code):
    if address:
        try:
            ray.init(address=address, runtime_env=code_runtime_env() if ship_code else None, log_to_driver=False)
        except Exception as exc:  # noqa: BLE001  (unreachable, wrong token, version mismatch: all the user's setup)
            root = exc
            while root.__cause__ is not None:  # Ray wraps the reason (e.g. the auth error) in ConnectionError
                root = root.__cause__
            why = _last_line(exc) if root is exc else f"{_last_line(exc)}: {_last_line(root)}"
            raise RayJoinError(f"cannot join the Ray cluster at {address}: {why}") from None
        return
    runtime_env = code_runtime_env() if ship_code and not _local_workers_import_driver_code() else None
    ray.init(num_cpus=int(num_cpus or os.cpu_count() or 1), include_dashboard=False, log_to_driver=False,
             runtime_env=runtime_env)


def _error_text(exc) -> str:
    cause = getattr(exc, "cause", None)  # RayTaskError: the original exception
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}"
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[-1] if text else ''}"


def _cancel(ray, refs):
    for ref in refs:
        try:
            ray.cancel(ref, force=True)
        except Exception:  # noqa: BLE001  (already finished or gone: nothing to cancel)
            pass


def run_tasks(task, jobs, address=None, num_cpus=None, progress=None, on_result=None, ship_code=True) -> list:
    """Run ``task(*job)`` for every job as a Ray task; the results in job order.

    Parameters
    ----------
    task : callable
        A module-level function run on the workers; it must be importable there or registered
        for pickling by value (tests inject failures this way).
    jobs : iterable of tuple
        The positional arguments of ``task``.
    address : str, optional
        Join this Ray cluster (default ``RAY_ADDRESS``, else start a local Ray).
    num_cpus : int, optional
        CPUs of a local Ray (default ``os.cpu_count()``).
    progress : callable, optional
        ``progress()`` after every finished task (failed ones too).
    on_result : callable, optional
        ``on_result(index, result)`` as each task finishes, before ``progress``: ``index`` into
        ``jobs``, ``result`` the task's return value or the failure dict.
    ship_code : bool
        Ship the driver's ``voroflock_env`` and ``baselines`` to the workers (see the module
        docstring); ignored when Ray is already initialised.

    Returns
    -------
    list
        One entry per job: the task's result, or a :class:`TaskFailure` for a task that failed
        twice.

    Raises
    ------
    RayUnavailableError
        ray is not installed.
    RayJoinError
        ``address`` given and the cluster cannot be joined.
    RayInterrupted
        On Ctrl-C (also one raised by ``on_result`` or ``progress``), after cancelling the
        outstanding tasks.
    """
    ray = import_ray()
    jobs = list(jobs)
    started = init_ray(address, num_cpus, ship_code)
    results: list = [None] * len(jobs)
    pending: list = []
    try:
        remote = ray.remote(max_retries=1, retry_exceptions=True)(task)
        index = {}
        for i, job in enumerate(jobs):
            index[remote.remote(*job)] = i
        pending = list(index)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                try:
                    results[i] = ray.get(ref)
                except KeyboardInterrupt:
                    raise
                except Exception as exc:  # noqa: BLE001  (failed twice: keep the others)
                    results[i] = TaskFailure(_error_text(exc))
                if on_result is not None:
                    on_result(i, results[i])
                if progress is not None:
                    progress()
    except KeyboardInterrupt:
        _cancel(ray, pending)
        raise RayInterrupted(results) from None
    except BaseException:
        _cancel(ray, pending)  # a reused Ray would otherwise go on running them
        raise
    finally:
        if started:
            ray.shutdown()
    return results
