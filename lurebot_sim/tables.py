"""The one schema mechanism: named values with their type, default, bounds and the reason for the bounds.

A room declares each value once, as a field of its dataclass made with :func:`value`:
the default, the type (the default's unless given), the admissible range or
choices, the unit where the value is physical and the *reason* for the bound,
which every error shows. A dataclass derived from :class:`Table` checks every such
field in ``__post_init__`` (:meth:`Bound.check`; an integer becomes a float where a
number belongs), so one check runs however the values arrive:

* from Python: ``PIDConfig(v_max=5)``;
* from a table of an experiment file: ``[pid] v_max = 5`` (:meth:`Table.from_table`,
  which first refuses an unknown key, naming the closest known one);
* from a command-line setting ``pid.v_max=5`` (:func:`parse_setting`: the value is
  read as TOML), which the runner applies as a value of the file's table.

Every error is a :class:`TableError` naming the key and the value; the caller adds
the file and the table. This module imports no other room of the project.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import numbers
import tomllib
from typing import Any, Callable, Mapping

_BOUND = "bound"


def read_toml(path) -> dict[str, Any]:
    """The TOML document in file ``path``; a file that is missing, a folder, not UTF-8 text or not TOML is refused
    (ValueError; FileNotFoundError when missing) naming the file."""
    from pathlib import Path

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: a folder, where a TOML file was expected")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text (UTF-8) TOML file: byte {exc.start} is "
                         f"{exc.object[exc.start:exc.start + 1]!r}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


class TableError(ValueError, TypeError):
    """A key is unknown or its value not admissible; ``key`` names it (and ``table`` its table where the
    error says), ``message`` says why. A ValueError, and a TypeError as well (a wrong type is one of its cases).
    """

    def __init__(self, key: str, message: str, table: str | None = None):
        where = " ".join(w for w in (f"[{table}]" if table else "", key) if w)
        super().__init__(f"{where}: {message}" if where else message)
        self.key, self.message, self.table = key, message, table


_NAMES = {float: "a number", int: "an integer", bool: "true or false", str: "a string", list: "a list",
          dict: "a table"}


@dataclasses.dataclass(frozen=True)
class Bound:
    """What one value admits, and why.

    kind : float (integers admitted), int (integral floats admitted), bool, str, list, dict, or tuple (a list of
        ``size`` numbers of type ``item``, any number when ``size`` is None).
    lo, hi : the range (None: unbounded); ``lo_open`` / ``hi_open`` exclude the end points.
    unit, reason : shown in the error of a value out of range (the reason says why the range is what it is).
    choices : the admitted values (a container, or a function returning one, asked when a value is checked).
    test : a further check, returning what is wrong with a value (or None).
    optional : None is admitted; ``null`` is the value that stands for None in a table (TOML has no null).
    doc : what the value is. key : the table's name of the field where it differs from the field's.
    table : whether the field is a key of the table (False: the room sets it, e.g. the control period).
    """

    kind: type = float
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    reason: str = ""
    choices: Any = None
    lo_open: bool = False
    hi_open: bool = False
    test: Callable[[Any], str | None] | None = None
    optional: bool = False
    null: Any = None
    size: int | None = None
    item: type = float
    doc: str = ""
    key: str | None = None
    table: bool = True

    def expected(self) -> str:
        if self.kind is tuple:
            what = "integers" if self.item is int else "numbers"
            return f"a list of {self.size} {what}" if self.size is not None else f"a list of {what}"
        return _NAMES[self.kind]

    def check(self, key: str, value: Any) -> Any:
        """``value`` converted (ints to floats where a number belongs, lists of numbers to tuples), or TableError."""
        if value is None and self.optional:
            return None
        if not _is(value, self.kind, self.item, self.size):
            raise TableError(key, f"must be {self.expected()}; got {type(value).__name__} {value!r}")
        v = _convert(value, self.kind, self.item)
        choices = self.choices() if callable(self.choices) else self.choices
        if choices is not None and v not in choices:
            raise TableError(key, f"must be one of {list(choices)}; got {value!r}")
        if self.kind in (float, int):
            if not math.isfinite(v):
                raise TableError(key, f"must be finite; got {value!r}")
            lo_bad = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
            hi_bad = self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi)
            if lo_bad or hi_bad:
                unit = f" {self.unit}" if self.unit else ""
                why = f" ({self.reason})" if self.reason else ""
                raise TableError(key, f"must {self.describe_range()}{unit}{why}; got {value!r}")
        problem = self.test(v) if self.test is not None else None
        if problem:
            raise TableError(key, f"{problem}; got {value!r}")
        return v

    def describe_range(self) -> str:
        """``lie in [0, 60]``, ``be an integer >= 1``, ``be a number > 0``."""
        if self.lo is not None and self.hi is not None:
            return (f"lie in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"be {self.expected()} {'>' if self.lo_open else '>='} {self.lo:g}"
        return f"be {self.expected()} {'<' if self.hi_open else '<='} {self.hi:g}"


def _is(v, kind, item=float, size=None) -> bool:
    if isinstance(v, bool) or kind is bool:
        return kind is bool and isinstance(v, bool)
    if kind is float:
        return isinstance(v, numbers.Real)
    if kind is int:
        return isinstance(v, numbers.Integral) or (isinstance(v, float) and v.is_integer())
    if kind is tuple:
        return isinstance(v, (list, tuple)) and (size is None or len(v) == size) and all(_is(x, item) for x in v)
    return isinstance(v, kind)


def _convert(v, kind, item=float):
    if kind in (float, int):
        return kind(v)
    if kind is tuple:
        return tuple(item(x) for x in v)
    return list(v) if kind is list else dict(v) if kind is dict else v


def value(default: Any = dataclasses.MISSING, lo: float | None = None, hi: float | None = None, unit: str = "",
          reason: str = "", *, kind: type | None = None, **options) -> Any:
    """A dataclass field with its :class:`Bound`: ``kp_v: float = value(0.96, 0.0, 60.0, "1/s", "why")``.

    The type is the default's unless ``kind`` says; no default makes the key required. ``options``: the
    other fields of :class:`Bound`.
    """
    kind = kind or (list if isinstance(default, list) else type(default))
    bound = Bound(kind, lo, hi, unit, reason, **options)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata={_BOUND: bound})
    return dataclasses.field(default=default, metadata={_BOUND: bound})


def fields_of(cls) -> dict[str, tuple[str, Bound]]:
    """The table's keys of a :class:`Table` dataclass: key -> (field name, its bound)."""
    out = {}
    for f in dataclasses.fields(cls):
        b = f.metadata.get(_BOUND)
        if b is not None and b.table:
            out[b.key or f.name] = (f.name, b)
    return out


def bounds(cls) -> dict[str, Bound]:
    """The table's keys of a :class:`Table` dataclass and their bounds."""
    return {k: b for k, (_, b) in fields_of(cls).items()}


def suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(table: Any, known, noun: str = "key") -> Mapping[str, Any]:
    """``table`` if it is a table of known keys, else :class:`TableError` naming the first unknown one (and the
    closest known one). A non-finite number is refused first, whatever its key."""
    if not isinstance(table, Mapping):
        raise TableError("", f"must be a table; got {type(table).__name__} {table!r}")
    for key, v in table.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise TableError(key, f"must be finite; got {v!r}")
        if key not in known:
            raise TableError(key, f"unknown {noun}{suggest(key, known)}; known: {sorted(known)}")
    return table


def problem(read, table: Any) -> str | None:
    """The message of the :class:`TableError` that ``read(table)`` raises, None if it raises none: a field's
    ``test`` (:func:`value`) made of another table's reader (``problem(TrackerConfig.from_table, v)``)."""
    try:
        read(table)
    except TableError as exc:
        return str(exc)
    return None


def read_table(table: Any, bounds: Mapping[str, Bound], noun: str = "key") -> dict[str, Any]:
    """Every value of ``table`` checked against ``bounds`` (keys of no dataclass: the physical parameters)."""
    return {k: bounds[k].check(k, v) for k, v in check_keys(table, bounds, noun).items()}


class Table:
    """Base of a dataclass whose fields are declared with :func:`value`: checked when built, read from tables."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            b = f.metadata.get(_BOUND)
            if b is not None:
                object.__setattr__(self, f.name, b.check(f.name, getattr(self, f.name)))

    @classmethod
    def from_table(cls, table: Any, **fixed):
        """The dataclass of a table's values (``fixed``: fields that are no key of it, set by the caller).

        Raises :class:`TableError` naming an unknown key, a missing required one or a value out of its bound.
        """
        known = fields_of(cls)
        check_keys(table, known)
        values = {}
        for key, (name, b) in known.items():
            if key in table:
                v = table[key]
                values[name] = None if b.null is not None and v == b.null and not isinstance(v, bool) else v
            elif _required(cls, name):
                raise TableError(key, f"required key is missing ({b.doc})")
        try:
            return cls(**values, **fixed)
        except TableError as exc:
            names = {name: key for key, (name, _) in known.items()}
            raise TableError(names.get(exc.key, exc.key), exc.message) from None

    def to_table(self) -> dict[str, Any]:
        """The table's keys and values (the inverse of :meth:`from_table`; None written as the bound's null)."""
        out = {}
        for key, (name, b) in fields_of(type(self)).items():
            v = getattr(self, name)
            out[key] = b.null if v is None and b.null is not None else list(v) if isinstance(v, tuple) else v
        return out


def _required(cls, name: str) -> bool:
    f = cls.__dataclass_fields__[name]
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def parse_setting(text: str) -> tuple[str, Any]:
    """A setting ``TABLE.KEY=VALUE`` as ``("TABLE.KEY", value)``: the value read as TOML (``pid.kp_v=1.2``,
    ``pid.derivative_kick=true``, ``gap.conditions=["dli_sp", "dli_bp"]``); text that is no TOML value, a bare
    word, is a string (``pid.variant=position``). The value is checked where it is applied, as a table's."""
    name, eq, raw = text.partition("=")
    table, dot, key = name.strip().partition(".")
    if not eq or not dot or not table or not key:
        raise TableError(text, "a setting is written TABLE.KEY=VALUE, e.g. pid.kp_v=1.2")
    try:
        return f"{table}.{key}", tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return f"{table}.{key}", raw.strip()
