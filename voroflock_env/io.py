"""Atomic file output: nothing a user made is left half-written.

Every output (scenario files, metrics, trajectories, figures, animations) goes through
:func:`atomic_write`: the content is written to a temporary file in the destination folder and
renamed over the target, so a crash or Ctrl-C leaves either the old file or the new one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "write_text_atomic", "write_json_atomic", "write_npz_atomic"]


def atomic_write(path, write) -> Path:
    """Call ``write(tmp_path)`` and rename the result to ``path``.

    The folder is created if needed; the file gets the usual permissions (``0666 & ~umask``:
    ``mkstemp`` alone would make it private).  On any error the temporary file is removed and the
    error re-raised.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path, text: str) -> Path:
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic_write(path, write)


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def write_json_atomic(path, data) -> Path:
    """``data`` as indented JSON (numpy scalars and arrays converted)."""
    return write_text_atomic(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def write_npz_atomic(path, **arrays) -> Path:
    """Arrays as an uncompressed ``.npz``."""

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    return atomic_write(path, write)
