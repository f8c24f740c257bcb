"""One declaration per parameter: its range, unit and a one-line doc live on the dataclass field.

A parameter dataclass declares each field once,

    speed_limit_mps: float = param(0.2, gt=0.0, le=2.0, unit="m/s", doc="top linear speed")

and calls `check_params(self)` first thing in `__post_init__`. Validation, the config's error
messages and the console's input ranges read that declaration (`spec_of`, `Spec.describe`,
`Spec.limits`), so a range is written in one place.

What `check_params` checks, by the field's annotation:
- float: a real number (not a bool), finite, inside the range (ge / gt: at least / more than;
  le / lt: at most / less than), one of `choices` when they are given;
- int: an integer (not a bool), inside the range, one of `choices`;
- bool, str, an enum, another dataclass: an instance of it (a str one of `choices`);
- tuple[X, X] / tuple[X, ...]: a tuple (of that length), each entry checked as an X against
  the same declaration (messages name `field[i]`);
- X | None: None passes.
A bound may be another field of the same object (`Ref("period_s")`, optionally scaled): "at
least one control period". Fields with such a bound are checked after the others, so that a
bad referenced field is the one named.

Every refusal is a `ParamError` (a ValueError) naming the field, in one format:
"name: expected LO .. HI UNIT, got VALUE" (or "at least LO", "one of A, B", with "(LO
excluded)" for an open end). Rules that are not a range (two fields that must differ, a whole
multiple) raise `ParamError` from `__post_init__` themselves, after `check_params`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import numbers
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

_T = TypeVar("_T")
_META_KEY = "semg.param"


class ParamError(ValueError):
    """A parameter outside its declaration. name: the field (or `field[i]`); problem: what
    was expected and what came, e.g. "expected 0 .. 2 m/s (0 excluded), got 2.5"."""

    def __init__(self, name: str, problem: str) -> None:
        super().__init__(name, problem)
        self.name = name
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.name}: {self.problem}"


@dataclass(frozen=True, slots=True)
class Ref:
    """A bound given by another field of the same object, times `scale`."""

    field: str
    scale: float = 1.0

    def value(self, obj: object) -> float:
        return float(getattr(obj, self.field)) * self.scale

    def text(self) -> str:
        return self.field if self.scale == 1.0 else f"{show_number(self.scale)} * {self.field}"


Bound = float | Ref | None


@dataclass(frozen=True, slots=True)
class Spec:
    """The declaration of one field (see the module docstring; made by `declare`). lo / hi: the
    ends of the range, None where open-ended; lo_open / hi_open: that end is excluded."""

    doc: str
    lo: Bound = None
    hi: Bound = None
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] = ()

    def limits(self, obj: object | None = None) -> tuple[float | None, float | None]:
        """(lo, hi) as numbers; a `Ref` bound is read from obj (None without an obj)."""
        return _resolve(self.lo, obj), _resolve(self.hi, obj)

    def admits(self, value: float, obj: object | None = None) -> bool:
        """True if the number lies inside the range (and is one of the choices, if any)."""
        if not math.isfinite(value):
            return False
        if self.choices and value not in self.choices:
            return False
        lo, hi = self.limits(obj)
        if lo is not None and (value < lo or (self.lo_open and value == lo)):
            return False
        return hi is None or not (value > hi or (self.hi_open and value == hi))

    def describe(self, obj: object | None = None) -> str:
        """The expected values in words: "0 .. 2 m/s (0 excluded)", "at least 1", "one of a, b";
        "" when anything goes. With obj, a `Ref` bound shows its value: "period_s (0.05)"."""
        unit = f" {self.unit}" if self.unit else ""
        if self.choices:
            return "one of " + ", ".join(_show(c) for c in self.choices) + unit
        lo, hi = _bound_text(self.lo, obj), _bound_text(self.hi, obj)
        if lo and hi:
            left_out = [t for t, is_open in ((lo, self.lo_open), (hi, self.hi_open)) if is_open]
            note = f" ({' and '.join(left_out)} excluded)" if left_out else ""
            return f"{lo} .. {hi}{unit}{note}"
        if lo:
            return f"{'more than' if self.lo_open else 'at least'} {lo}{unit}"
        if hi:
            return f"{'less than' if self.hi_open else 'at most'} {hi}{unit}"
        return ""


def declare(
    *,
    doc: str,
    ge: Bound = None,
    gt: Bound = None,
    le: Bound = None,
    lt: Bound = None,
    unit: str = "",
    choices: Sequence[Any] = (),
) -> Spec:
    """A declaration: doc, the range (ge / gt: at least / more than; le / lt: at most / less
    than, at most one of each pair), unit and choices."""
    if (ge is not None and gt is not None) or (le is not None and lt is not None):
        raise TypeError("declare: give at most one of ge / gt and one of le / lt")
    lo, hi = (gt if ge is None else ge), (lt if le is None else le)
    return Spec(doc, lo, hi, unit, gt is not None, lt is not None, tuple(choices))


class Declaration(typing.TypedDict, total=False):
    """The keywords of `declare` after doc, for `param`."""

    ge: Bound
    gt: Bound
    le: Bound
    lt: Bound
    unit: str
    choices: Sequence[Any]


def param(default: _T, *, doc: str, **declaration: typing.Unpack[Declaration]) -> _T:
    """A dataclass field with its declaration (`declare`; see the module docstring)."""
    spec = declare(doc=doc, **declaration)
    return dataclasses.field(default=default, metadata={_META_KEY: spec})


def spec_of(cls: type[Any], name: str) -> Spec | None:
    """The declaration of field `name` of the dataclass `cls`, None if it has none."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            found = f.metadata.get(_META_KEY)
            return found if isinstance(found, Spec) else None
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def check_params(obj: object) -> None:
    """Check every declared field of the dataclass instance obj; raises `ParamError`."""
    cls: Any = type(obj)
    for name, spec, kind in _plan(cls):
        _check(obj, name, getattr(obj, name), spec, kind)


def check_value(
    name: str, value: object, spec: Spec, *, kind: type[Any] = float, obj: object | None = None
) -> None:
    """Check one value that is not a dataclass field (an argument, an input) against `spec`,
    as `check_params` checks a field annotated `kind`; `Ref` bounds are read from obj. Raises
    `ParamError`."""
    _check_one(obj, name, value, spec, kind)


def show_number(x: float) -> str:
    """A bound as people write it: 2 (not 2.0), 0.05, 1e6, 1e-6, 6.28319."""
    if isinstance(x, numbers.Integral):
        return str(int(x))
    mantissa, e, exponent = f"{x:.6g}".partition("e")
    return f"{mantissa}e{int(exponent)}" if e else mantissa


# ---- internals ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Kind:
    """What the annotation asks for: base type, None allowed, tuple entries (fixed or any)."""

    base: Any
    optional: bool = False
    tuple_len: int | None = None  # entries of a fixed-length tuple
    is_tuple: bool = False


@functools.cache
def _plan(cls: type[Any]) -> tuple[tuple[str, Spec, _Kind], ...]:
    hints = typing.get_type_hints(cls)
    plain: list[tuple[str, Spec, _Kind]] = []
    referring: list[tuple[str, Spec, _Kind]] = []
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(_META_KEY)
        if not isinstance(spec, Spec):
            continue
        entry = (f.name, spec, _kind(hints[f.name]))
        (referring if isinstance(spec.lo, Ref) or isinstance(spec.hi, Ref) else plain).append(entry)
    return (*plain, *referring)


def _kind(tp: Any) -> _Kind:
    optional = False
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(members) < len(typing.get_args(tp))
        tp = members[0]
    if typing.get_origin(tp) is tuple:
        entries = typing.get_args(tp)
        variadic = len(entries) == 2 and entries[1] is Ellipsis
        return _Kind(entries[0], optional, None if variadic else len(entries), True)
    return _Kind(tp, optional)


def _check(obj: object, name: str, value: Any, spec: Spec, kind: _Kind) -> None:
    if value is None and kind.optional:
        return
    if not kind.is_tuple:
        _check_one(obj, name, value, spec, kind.base)
        return
    if not isinstance(value, tuple) or (
        kind.tuple_len is not None and len(value) != kind.tuple_len
    ):
        size = "" if kind.tuple_len is None else f" of {kind.tuple_len}"
        raise ParamError(name, f"expected a tuple{size} values, got {value!r}")
    for i, item in enumerate(value):
        _check_one(obj, f"{name}[{i}]", item, spec, kind.base)


def _check_one(obj: object, name: str, value: Any, spec: Spec, base: Any) -> None:
    wanted = spec.describe(obj)
    if base is float or base is int:
        integral = isinstance(value, numbers.Integral)
        is_number = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not is_number or (base is int and not integral):
            what = "an integer" if base is int else "a number"
            raise ParamError(
                name, f"expected {what}{' ' + wanted if wanted else ''}, got {value!r}"
            )
        if not spec.admits(float(value), obj):
            raise ParamError(name, f"expected {wanted or 'a finite number'}, got {_show(value)}")
        return
    if isinstance(base, type) and issubclass(base, enum.Enum):
        if not isinstance(value, base):
            members = ", ".join(repr(m.value) for m in base)
            raise ParamError(name, f"expected one of {members}, got {value!r}")
        return
    if isinstance(base, type) and not isinstance(value, base):
        raise ParamError(name, f"expected a {base.__name__}, got {value!r}")
    if spec.choices and value not in spec.choices:
        raise ParamError(name, f"expected {wanted}, got {value!r}")


def _resolve(bound: Bound, obj: object | None) -> float | None:
    if isinstance(bound, Ref):
        return None if obj is None else bound.value(obj)
    return bound


def _bound_text(bound: Bound, obj: object | None) -> str:
    if bound is None:
        return ""
    if isinstance(bound, Ref):
        return bound.text() if obj is None else f"{bound.text()} ({show_number(bound.value(obj))})"
    return show_number(bound)


def _show(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return repr(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    return repr(float(value))
