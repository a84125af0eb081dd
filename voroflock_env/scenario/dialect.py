"""The YAML dialect of scenario files, and the field checks that read values out of it.

YAML dialect
------------
Files are read with ``yaml.safe_load`` semantics plus these changes: duplicate keys are errors,
``1e-9`` (no dot, YAML 1.2 style) is a float, not a string, and the input limits of
:class:`~.limits.ScenarioLimits` hold while the document is composed (before any Python value
is built): nesting depth (``yaml_depth``), nodes counted with every alias expanded
(``yaml_nodes``, so an alias bomb fails after a few thousand nodes), no recursive aliases; an
integer written with more than :data:`_INT_CHARS` characters is not converted (Python refuses to
convert 4,300+ digits, and no field takes such a number) but read as a :class:`_BigInt` that
the field checks reject, naming the field.  :func:`_yaml_load` turns every YAML problem into
one-line :class:`~voroflock_env.errors.ConfigError` messages with the line and column.
Scenarios are written back with :class:`_Dumper`.

Field checks
------------
:class:`_Ctx` checks one value at a time (a mapping and its keys, a number, an integer, a
string, a sequence, a point, a box) and returns it converted; every problem raises
:class:`~voroflock_env.errors.ConfigError` with one line ``SOURCE: FIELD: what was expected,
got what``.  :func:`_show`, :func:`_fmt` and :func:`_fmt_box` format values for those messages;
they are bounded in length and in cost whatever the value (a 5,000-digit integer, a structure
of 10⁹ aliased items, a self-containing list), and :meth:`_Ctx.fail` keeps every message on
one line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import numpy as np
import yaml

from ..errors import ConfigError
from .limits import ScenarioLimits, current_limits

#: A point (x, y) in m, as the specs store it.
Point = tuple[float, float]

#: Integer scalars longer than this (characters) are read as :class:`_BigInt`.
_INT_CHARS = 100
#: Longest message :meth:`_Ctx.fail` raises (characters); longer ones are cut.
_MAX_MESSAGE = 1000
#: Integers a field check accepts at most in absolute value (numpy int64 holds them).
_INT_MAX = 2**63 - 1


# ============================================================================ YAML dialect


class _BigInt:
    """An integer scalar of the file too long to convert (more than :data:`_INT_CHARS` characters).

    No field accepts one: the field checks reject it with a message that shows its length.
    """

    __slots__ = ("digits", "negative")

    def __init__(self, digits: int, negative: bool = False) -> None:
        self.digits = int(digits)
        self.negative = bool(negative)

    def __repr__(self) -> str:
        return f"<{'a negative' if self.negative else 'an'} integer of {self.digits:,} digits>"


class _LimitError(yaml.YAMLError):
    """A YAML document over one of the limits (depth, expanded nodes, recursive alias)."""

    def __init__(self, message: str, mark=None, hint: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark
        self.hint = hint


class _Loader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys, reads ``1e-9`` as a float and enforces the
    YAML limits of :class:`~.limits.ScenarioLimits` while composing."""

    limits: ScenarioLimits = ScenarioLimits()

    def __init__(self, stream) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0              # nodes so far, each alias counted as its whole subtree
        self._sizes: dict[int, int] = {}   # id(node) -> expanded size, for finished nodes

    def compose_node(self, parent, index):
        lim = self.limits
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = super().compose_node(parent, index)
            size = self._sizes.get(id(node))
            if size is None:  # the anchor's node is still being composed
                raise _LimitError(f"recursive alias *{_cut(event.anchor, 40)} (an alias inside "
                                  f"the node it names)", event.start_mark)
            self._count(size, event.start_mark)
            return node
        self._depth += 1
        if self._depth > lim.yaml_depth:
            raise _LimitError(f"is nested more than {lim.yaml_depth} levels deep",
                              self.peek_event().start_mark, lim.hint("yaml_depth"))
        mark = self.peek_event().start_mark
        self._count(1, mark)
        node = super().compose_node(parent, index)
        self._depth -= 1
        size = 1
        if isinstance(node, yaml.SequenceNode):
            size += sum(self._sizes.get(id(c), 1) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            size += sum(self._sizes.get(id(k), 1) + self._sizes.get(id(v), 1) for k, v in node.value)
        self._sizes[id(node)] = size
        return node

    def _count(self, n: int, mark) -> None:
        self._nodes += n
        cap = self.limits.yaml_nodes
        if self._nodes > cap:
            raise _LimitError(f"has more than {cap:,} nodes with aliases expanded (an alias bomb?)",
                              mark, self.limits.hint("yaml_nodes"))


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
                "while constructing a mapping", node.start_mark, f"found duplicate key {_show(key)}",
                key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


def _construct_int(loader: _Loader, node: yaml.ScalarNode):
    text = str(node.value).replace("_", "")
    if len(text) > _INT_CHARS:
        return _BigInt(len(text.lstrip("+-")), text.startswith("-"))
    return yaml.constructor.SafeConstructor.construct_yaml_int(loader, node)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _yaml_load(text: str, source: str, limits: ScenarioLimits | None = None):
    """Parse ``text`` in the scenario dialect; every problem is a one-line ConfigError."""
    lim = current_limits(limits)
    if len(text) > lim.yaml_bytes:
        raise ConfigError(f"{source}: the YAML text has {len(text):,} characters, more than the "
                          f"cap of {lim.yaml_bytes:,} ({lim.hint('yaml_bytes')})")
    loader_cls = _loader_for(lim)
    try:
        return yaml.load(text, Loader=loader_cls)  # noqa: S506 - a SafeLoader subclass
    except _LimitError as e:
        where = _where(e.mark)
        hint = f" ({e.hint})" if e.hint else ""
        raise ConfigError(_one_line(f"{source}: YAML {e.message}{where}{hint}")) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        context = getattr(e, "context", None)
        ctx = f" ({context})" if context else ""
        raise ConfigError(_one_line(f"{source}: malformed YAML: {problem}{ctx}{_where(mark)}")) from None
    except RecursionError:
        raise ConfigError(f"{source}: YAML nested too deeply to read (the cap yaml_depth is "
                          f"{lim.yaml_depth:,})") from None
    except (ValueError, OverflowError, TypeError) as e:  # a scalar PyYAML could not convert
        raise ConfigError(_one_line(f"{source}: malformed YAML: {_cut(str(e), 200)}")) from None


_LOADERS: dict[ScenarioLimits, type] = {}


def _loader_for(lim: ScenarioLimits) -> type:
    """The :class:`_Loader` subclass that enforces ``lim`` (cached: one per distinct limits)."""
    if lim == _Loader.limits:
        return _Loader
    cls = _LOADERS.get(lim)
    if cls is None:
        if len(_LOADERS) > 64:
            _LOADERS.clear()
        cls = _LOADERS[lim] = type("_LimitedLoader", (_Loader,), {"limits": lim})
    return cls


def _where(mark) -> str:
    return f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""


class _Dumper(yaml.SafeDumper):
    pass


# ============================================================================ field checks


class _Ctx:
    """Error reporting for one source: every message is ``SOURCE: FIELD: text``.

    ``limits`` are the caps the parser applies (:class:`~.limits.ScenarioLimits`).
    """

    def __init__(self, source: str, limits: ScenarioLimits | None = None) -> None:
        self.source = source
        self.limits = limits if limits is not None else ScenarioLimits()

    def fail(self, path: str, msg: str):
        raise ConfigError(_one_line(f"{self.source}: {path}: {msg}" if path else f"{self.source}: {msg}"))

    def over(self, path: str, what: str, cap: int, name: str):
        """Fail on ``path``: ``what`` (the value, in words) is more than limit ``name`` = ``cap``."""
        self.fail(path, f"{what}, more than the cap of {cap:,} ({self.limits.hint(name)})")

    # -- structure
    def mapping(self, value, path: str) -> Mapping:
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {_show(value)}")
        for key in value:
            if not isinstance(key, str):
                self.fail(path, f"keys must be strings, got {_show(key)}")
        return value

    def keys(self, value: Mapping, path: str, required: tuple = (), optional: tuple = ()) -> None:
        allowed = tuple(required) + tuple(optional)
        for key in value:
            if key not in allowed:
                self.fail(_join(path, _cut(key, 60)), f"unknown key {_show(key)} (allowed in "
                          f"{path or 'the top level'}: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                self.fail(_join(path, key), "missing required key")

    # -- scalars
    def number(self, value, path: str, *, minimum: float | None = None, strict: bool = False,
               maximum: float | None = None) -> float:
        if isinstance(value, _BigInt):
            self.fail(path, f"expected a finite number, got {_show(value)} (too large)")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            self.fail(path, f"expected a number, got {_show(value)}")
        try:
            v = float(value)
        except OverflowError:
            v = math.inf
        if not math.isfinite(v):
            big = " (too large)" if isinstance(value, (int, _BigInt)) else ""
            self.fail(path, f"expected a finite number, got {_show(value)}{big}")
        if minimum is not None and (v <= minimum if strict else v < minimum):
            self.fail(path, f"expected a number {'>' if strict else '>='} {minimum:g}, got {_show(value)}")
        if maximum is not None and v > maximum:
            self.fail(path, f"expected a number <= {maximum:g}, got {_show(value)}")
        return v

    def integer(self, value, path: str, *, minimum: int = 0, what: str | None = None,
                cap: int | None = None, limit: str | None = None, unit: str = "") -> int:
        """An integer >= ``minimum``; with ``cap``, at most ``cap`` (limit ``limit`` names it)."""
        if isinstance(value, _BigInt) and not value.negative:
            if cap is not None:
                self.over(path, f"{_show(value)}", cap, limit or "")
            self.fail(path, f"expected an integer below 2^63, got {_show(value)}")
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            if what is None:
                what = {0: "a non-negative integer", 1: "a positive integer"}.get(
                    minimum, f"an integer >= {minimum}")
            self.fail(path, f"expected {what}, got {_show(value)}")
        if cap is not None and value > cap:
            self.over(path, _show_int(value) + (unit if abs(int(value)).bit_length() <= 200 else ""),
                      cap, limit or "")
        if value > _INT_MAX:
            self.fail(path, f"expected an integer below 2^63, got {_show(value)}")
        return int(value)

    def string(self, value, path: str, *, nonempty: bool = False) -> str:
        if not isinstance(value, str) or (nonempty and not value.strip()):
            self.fail(path, f"expected a {'non-empty ' if nonempty else ''}string, got {_show(value)}")
        return value

    def seq(self, value, path: str, what: str, *, cap: int | None = None, limit: str | None = None,
            items: str = "items") -> list:
        """A list or tuple; with ``cap``, of at most ``cap`` items (checked before converting)."""
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            self.fail(path, f"expected {what}, got {_show(value)}")
        if cap is not None and len(value) > cap:
            self.over(path, f"{len(value):,} {items}", cap, limit or "")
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


# ============================================================================ bounded formatting

#: Longest text :func:`_show` returns (characters).
_SHOW_LEN = 60
#: Items of a collection, and levels of nesting, :func:`_show` looks at.
_SHOW_ITEMS = 6
_SHOW_LEVELS = 3


def _show(value) -> str:
    """A repr of ``value`` for messages: at most :data:`_SHOW_LEN` characters, built from at most
    a few items per level and :data:`_SHOW_LEVELS` levels, so it costs little for any value."""
    try:
        text = _brepr(value, 0)
    except Exception:  # noqa: BLE001 - a value whose repr fails still gets a message
        text = f"<{type(value).__name__}>"
    return _cut(text, _SHOW_LEN)


def _brepr(value, level: int) -> str:
    budget = _SHOW_LEN + 10
    if value is None or isinstance(value, (bool, np.bool_)):
        return repr(bool(value) if isinstance(value, np.bool_) else value)
    if isinstance(value, (int, np.integer)):
        return _show_int(int(value), commas=False)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, _BigInt):
        return repr(value)
    if isinstance(value, str):
        return repr(value[:budget]) + ("..." if len(value) > budget else "")
    if isinstance(value, (bytes, bytearray)):
        return repr(bytes(value[:budget])) + ("..." if len(value) > budget else "")
    if isinstance(value, np.ndarray):
        return f"array(shape={value.shape}, dtype={value.dtype})"
    if isinstance(value, Mapping):
        if level >= _SHOW_LEVELS:
            return "{...}"
        parts, length = [], 0
        for i, (k, v) in enumerate(value.items()):
            if i >= _SHOW_ITEMS or length > budget:
                parts.append("...")
                break
            part = f"{_brepr(k, level + 1)}: {_brepr(v, level + 1)}"
            parts.append(part)
            length += len(part) + 2
        return "{" + ", ".join(parts) + "}"
    if isinstance(value, (list, tuple, set, frozenset)):
        opening, closing = {list: "[]", tuple: "()"}.get(type(value), "{}")
        if level >= _SHOW_LEVELS:
            return f"{opening}...{closing}"
        parts, length = [], 0
        for i, v in enumerate(value):
            if i >= _SHOW_ITEMS or length > budget:
                parts.append("...")
                break
            part = _brepr(v, level + 1)
            parts.append(part)
            length += len(part) + 2
        if isinstance(value, tuple) and len(value) == 1:
            parts.append("")
        return opening + ", ".join(parts) + closing
    return _cut(repr(value), budget)  # scalars of the YAML safe schema: dates, timestamps


def _show_int(value, commas: bool = True) -> str:
    """An integer for messages: its digits if short, else how many digits it has (Python
    refuses to format integers of 4,300+ digits, and nobody reads 100)."""
    if isinstance(value, _BigInt):
        return repr(value)
    v = int(value)
    bits = abs(v).bit_length()
    if bits <= 200:
        return f"{v:,}" if commas else str(v)
    digits = int(bits * math.log10(2))
    if abs(v) >= 10 ** digits:
        digits += 1
    return f"<{'a negative' if v < 0 else 'an'} integer of {digits:,} digits>"


def _num(value) -> str:
    """A number for messages: ``:g`` for floats, :func:`_show_int` for integers."""
    if isinstance(value, (int, np.integer, _BigInt)) and not isinstance(value, bool):
        return _show_int(value)
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError, OverflowError):
        return _show(value)


def _cut(text, n: int) -> str:
    text = str(text)
    return text if len(text) <= n else text[:n - 3] + "..."


def _one_line(text: str) -> str:
    """``text`` without line breaks (escaped) and at most :data:`_MAX_MESSAGE` characters."""
    text = text.replace("\r", "\\r").replace("\n", "\\n")
    return _cut(text, _MAX_MESSAGE)


def _fmt(p) -> str:
    return f"({_num(p[0])}, {_num(p[1])})"


def _fmt_box(b) -> str:
    return "[" + ", ".join(_num(v) for v in b) + "]"
