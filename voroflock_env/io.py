"""Atomic file output: nothing a user made is left half-written.

Every output (scenario files, metrics, trajectories, figures, animations) goes through
:func:`atomic_write`: the content is written to a temporary file in the destination folder and
renamed over the target, so a crash, Ctrl-C or SIGTERM leaves either the old file or the new one,
and the temporary file is removed on any exception (``KeyboardInterrupt`` and ``SystemExit``
included).

Signals
-------
:func:`deferred_signals` is a ``with`` block in which SIGINT and SIGTERM are only *recorded*:
when the block ends the old handlers are back and a recorded signal is delivered to them (Ctrl-C
raises ``KeyboardInterrupt`` there).  The command line writes its small, critical outputs
(``scenario.yaml``, ``trajectory.npz``, ``metrics.json``...) inside such a block, so a second
Ctrl-C while they are written cannot cut them.  :func:`sigterm_as_interrupt` makes SIGTERM raise
:class:`Terminated` (a ``KeyboardInterrupt``), so a terminated command ends like an
interrupted one (what was finished is kept) instead of dying mid-write.  Both act only in the
main thread (elsewhere Python cannot install signal handlers) and are no-ops there.

JSON
----
:func:`write_json_atomic` writes strict JSON (RFC 8259): ``NaN``, ``Infinity`` and
``-Infinity`` are not JSON, so every non-finite float (Python or numpy, scalars and array
elements) is written as ``null`` (e.g. ``min_separation`` of a one-vehicle flock).

Names
-----
:func:`safe_component` turns a user-controlled name (a scenario's ``name:``, a policy spec) into
one harmless path component, so outputs named after it stay inside their folder.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "write_text_atomic", "write_json_atomic", "write_npz_atomic", "to_strict_json",
           "dumps_strict", "safe_component", "deferred_signals", "sigterm_as_interrupt", "Terminated",
           "interrupt_status"]

#: Signals that :func:`deferred_signals` holds back by default.
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


# ---------------------------------------------------------------------------------- signals
class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt by the handler of :func:`sigterm_as_interrupt`."""

    signum = signal.SIGTERM


_last_signal: list = []  # the last SIGINT/SIGTERM seen by the handlers here (for the exit status)


def interrupt_status(default: int = 130) -> int:
    """The exit status of an interrupted command: ``128 + signal`` of the last SIGINT/SIGTERM
    seen by the handlers of this module (130 for Ctrl-C, 143 for SIGTERM); ``default`` if none."""
    return 128 + int(_last_signal[-1]) if _last_signal else default


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_terminated(signum, frame):
    _last_signal.append(signum)
    raise Terminated()


@contextlib.contextmanager
def sigterm_as_interrupt():
    """While the block runs, SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``), and
    SIGINT is remembered for :func:`interrupt_status`; the old handlers are restored after."""
    _last_signal.clear()
    if not _in_main_thread():
        yield
        return
    old_term = signal.getsignal(signal.SIGTERM)
    old_int = signal.getsignal(signal.SIGINT)

    def on_int(signum, frame):
        _last_signal.append(signum)
        if callable(old_int):
            old_int(signum, frame)
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise_terminated)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_int)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)


def _deliver(signum, handler) -> None:
    """Act on a signal that arrived during a deferred block, as ``handler`` would have."""
    if handler is signal.SIG_IGN or handler is None:
        return
    if handler is signal.SIG_DFL:
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signum)  # the default action (terminate); the handler is back
        return
    handler(signum, None)


@contextlib.contextmanager
def deferred_signals(signals=DEFERRED_SIGNALS, message: str | None = None):
    """Hold back ``signals`` (default SIGINT and SIGTERM) while the block runs.

    A signal arriving in the block is recorded (and ``message``, if given, printed once on
    stderr); when the block ends the old handlers are restored and the first recorded signal is
    delivered to its old handler (Ctrl-C: ``KeyboardInterrupt`` after the block; SIGTERM under
    :func:`sigterm_as_interrupt`: :class:`Terminated`; default SIGTERM: the process ends).
    Blocks nest.  In a thread other than the main one the block runs with nothing deferred.
    """
    if not _in_main_thread():
        yield
        return
    pending: list = []

    def record(signum, frame):
        if not pending and message:
            try:
                print(message, file=sys.stderr, flush=True)
            except Exception:  # noqa: BLE001 - never fail in a handler
                pass
        pending.append(signum)

    old = {}
    try:
        for s in signals:
            old[s] = signal.getsignal(s)
            signal.signal(s, record)
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if pending:
            _deliver(pending[0], old.get(pending[0]))


# ---------------------------------------------------------------------------------- files
def atomic_write(path, write) -> Path:
    """Call ``write(tmp_path)`` and rename the result to ``path``.

    The folder is created if needed; the file gets the usual permissions (``0666 & ~umask``:
    ``mkstemp`` alone would make it private).  On any exception (``KeyboardInterrupt``,
    ``SystemExit`` and :class:`Terminated` included) the temporary file is removed and the
    exception re-raised: the previous version of ``path``, if any, is left as it was.  Creating
    and removing the temporary file are shielded from SIGINT/SIGTERM (:func:`deferred_signals`),
    so no signal can fall between them and the cleanup.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    umask = os.umask(0)
    os.umask(umask)
    tmp = None
    try:
        with deferred_signals():
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
            os.close(fd)
        write(tmp)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
        tmp = None
    finally:
        if tmp is not None:
            with deferred_signals():
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
    return path


def write_text_atomic(path, text: str) -> Path:
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic_write(path, write)


def to_strict_json(o):
    """``o`` with numpy scalars/arrays as Python values and every non-finite float as ``None``
    (recursively through dicts, lists and tuples), ready for ``json.dumps(allow_nan=False)``."""
    if isinstance(o, dict):
        return {_key(k): to_strict_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [to_strict_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return to_strict_json(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (float, np.floating)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, Path):
        return str(o)
    return o


def _key(k):
    if isinstance(k, (np.bool_, np.integer, np.floating)):
        k = k.item()
    if isinstance(k, float) and not math.isfinite(k):
        return str(k)
    return k


def _json_default(o):
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def dumps_strict(data, indent: int | None = 2) -> str:
    """Strict JSON text of ``data`` (:func:`to_strict_json`: non-finite floats as ``null``)."""
    return json.dumps(to_strict_json(data), indent=indent, allow_nan=False, default=_json_default)


def write_json_atomic(path, data) -> Path:
    """``data`` as indented, strict JSON (numpy scalars and arrays converted; NaN and
    +-Infinity, which JSON does not have, written as ``null``)."""
    return write_text_atomic(path, dumps_strict(data) + "\n")


def write_npz_atomic(path, **arrays) -> Path:
    """Arrays as an uncompressed ``.npz``."""

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    return atomic_write(path, write)


# ---------------------------------------------------------------------------------- names
_UNSAFE = re.compile(r"[^A-Za-z0-9_.+-]+")


def safe_component(name, fallback: str = "unnamed", max_length: int = 120) -> str:
    """``name`` as one safe path component: every run of characters other than letters,
    digits and ``_ . + -`` (path separators, spaces, control characters...) becomes
    ``_``, runs of dots become one ``.``, leading dots and dashes are dropped (no ``..``, no
    hidden file, no option-like name); empty results give ``fallback``.  At most ``max_length``
    characters."""
    s = _UNSAFE.sub("_", str(name))
    s = re.sub(r"\.{2,}", ".", s)
    s = s.lstrip(".-")
    s = s[:max_length].rstrip(".")
    return s or fallback
