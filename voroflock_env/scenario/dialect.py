"""The YAML dialect of scenario files, and the field checks that read values out of it.

YAML dialect
------------
Files are read with ``yaml.safe_load`` semantics plus two changes: duplicate keys are errors,
and ``1e-9`` (no dot, YAML 1.2 style) is a float, not a string (:func:`_yaml_load`, which also
turns YAML errors into one-line :class:`~voroflock_env.errors.ConfigError` messages with the
line and column).  Scenarios are written back with :class:`_Dumper`.

Field checks
------------
:class:`_Ctx` checks one value at a time (a mapping and its keys, a number, an integer, a
string, a sequence, a point, a box) and returns it converted; every problem raises
:class:`~voroflock_env.errors.ConfigError` with one line ``SOURCE: FIELD: what was expected,
got what``.  :func:`_show`, :func:`_fmt` and :func:`_fmt_box` format values for those messages.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import numpy as np
import yaml

from ..errors import ConfigError

#: A point (x, y) in m, as the specs store it.
Point = tuple[float, float]


# ============================================================================ YAML dialect


class _Loader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and reads ``1e-9`` as a float."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False):
    loader.flatten_mapping(node)
    out = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, "found an unhashable key",
                key_node.start_mark) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, f"found duplicate key {key!r}",
                key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _yaml_load(text: str, source: str):
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        context = getattr(e, "context", None)
        ctx = f" ({context})" if context else ""
        raise ConfigError(f"{source}: malformed YAML: {problem}{ctx}{where}") from None


class _Dumper(yaml.SafeDumper):
    pass


# ============================================================================ field checks


class _Ctx:
    """Error reporting for one source: every message is ``SOURCE: FIELD: text``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, msg: str):
        raise ConfigError(f"{self.source}: {path}: {msg}" if path else f"{self.source}: {msg}")

    # -- structure
    def mapping(self, value, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {_show(value)}")
        for key in value:
            if not isinstance(key, str):
                self.fail(path, f"keys must be strings, got {key!r}")
        return value

    def keys(self, value: Mapping, path: str, required: tuple = (), optional: tuple = ()) -> None:
        allowed = tuple(required) + tuple(optional)
        for key in value:
            if key not in allowed:
                self.fail(_join(path, key), f"unknown key {key!r} (allowed in "
                          f"{path or 'the top level'}: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                self.fail(_join(path, key), "missing required key")

    # -- scalars
    def number(self, value, path: str, *, minimum: float | None = None, strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            self.fail(path, f"expected a number, got {_show(value)}")
        v = float(value)
        if not math.isfinite(v):
            self.fail(path, f"expected a finite number, got {value!r}")
        if minimum is not None and (v <= minimum if strict else v < minimum):
            self.fail(path, f"expected a number {'>' if strict else '>='} {minimum:g}, got {value!r}")
        return v

    def integer(self, value, path: str, *, minimum: int = 0, what: str | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            if what is None:
                what = {0: "a non-negative integer", 1: "a positive integer"}.get(
                    minimum, f"an integer >= {minimum}")
            self.fail(path, f"expected {what}, got {_show(value)}")
        return int(value)

    def string(self, value, path: str, *, nonempty: bool = False) -> str:
        if not isinstance(value, str) or (nonempty and not value.strip()):
            self.fail(path, f"expected a {'non-empty ' if nonempty else ''}string, got {_show(value)}")
        return value

    def seq(self, value, path: str, what: str) -> list:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            self.fail(path, f"expected {what}, got {_show(value)}")
        return list(value)

    def point(self, value, path: str) -> Point:
        v = self.seq(value, path, "a point [x, y]")
        if len(v) != 2:
            self.fail(path, f"expected a point [x, y], got {_show(value)}")
        return (self.number(v[0], f"{path}[0]"), self.number(v[1], f"{path}[1]"))

    def box(self, value, path: str) -> tuple[float, float, float, float]:
        v = self.seq(value, path, "[xmin, ymin, xmax, ymax]")
        if len(v) != 4:
            self.fail(path, f"expected [xmin, ymin, xmax, ymax] (4 numbers), got {_show(value)}")
        b = tuple(self.number(x, f"{path}[{i}]") for i, x in enumerate(v))
        if not (b[0] < b[2] and b[1] < b[3]):
            self.fail(path, f"expected xmin < xmax and ymin < ymax, got {_show(value)}")
        return b  # type: ignore[return-value]


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fmt(p) -> str:
    return f"({float(p[0]):g}, {float(p[1]):g})"


def _fmt_box(b) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in b) + "]"
