"""Declarative bounds for config fields: the allowed range and unit sit beside the field.

A config dataclass declares each field with :func:`bounded` and calls :func:`validate`
in ``__post_init__``; a bad value raises one error naming the field, the value and what
was expected (``geometry.peg_width_mm=0 is invalid: expected > 0 mm``). Only the standard
library is imported, so the robot link's configs use it too.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Start:
    ...     tilt_range_deg: float = bounded(2.0, ge=0, lt=90, unit="deg")
    ...     def __post_init__(self):
    ...         validate(self, "start")
    >>> Start(tilt_range_deg=95.0)
    Traceback (most recent call last):
    ...
    ValueError: start.tilt_range_deg=95.0 is invalid: expected in [0, 90) deg
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Optional

_META_KEY = "peg_torchrl.bounds"


@dataclass(frozen=True)
class Bounds:
    """What a field may hold. Numbers: ``gt``/``ge`` below, ``lt``/``le`` above (finite
    unless ``finite=False``), ``integer`` for whole numbers; ``choices`` for a closed set;
    ``optional`` lets ``None`` through; ``unit`` and ``note`` go into the message."""

    gt: Optional[float] = None
    ge: Optional[float] = None
    lt: Optional[float] = None
    le: Optional[float] = None
    integer: bool = False
    choices: Optional[tuple] = None
    optional: bool = False
    finite: bool = True
    unit: str = ""
    note: str = ""

    def expected(self) -> str:
        """The allowed values in words (``> 0 mm``, ``in [0, 90) deg``, ``one of (...)``)."""
        if self.choices is not None:
            text = f"one of {tuple(self.choices)}"
        else:
            low = ("[", self.ge) if self.ge is not None else ("(", self.gt) if self.gt is not None else None
            high = ("]", self.le) if self.le is not None else (")", self.lt) if self.lt is not None else None
            if low and high:
                text = f"in {low[0]}{_num(low[1])}, {_num(high[1])}{high[0]}"
            elif low:
                text = f"{'>=' if low[0] == '[' else '>'} {_num(low[1])}"
            elif high:
                text = f"{'<=' if high[0] == ']' else '<'} {_num(high[1])}"
            else:
                text = "a finite number" if self.finite else "a number"
            if self.unit:
                text += f" {self.unit}"
            if self.integer:
                text = f"an integer {text}" if (low or high) else "an integer"
        if self.optional:
            text += " or None"
        if self.note:
            text += f" ({self.note})"
        return text

    def admits(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if self.choices is not None:
            return value in self.choices
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.integer and not isinstance(value, int):
            return False
        if self.finite and not math.isfinite(value):
            return False
        if math.isnan(value):
            return False
        return ((self.gt is None or value > self.gt) and (self.ge is None or value >= self.ge)
                and (self.lt is None or value < self.lt) and (self.le is None or value <= self.le))

    def check(self, name: str, value: Any, error: type[Exception] = ValueError) -> None:
        if not self.admits(value):
            raise error(f"{name}={value!r} is invalid: expected {self.expected()}")


#: A run's seed: numpy's global generator takes 32-bit seeds, and the env's streams and
#: torch's generator are seeded from the same number.
SEED = dict(ge=0, lt=2**32, integer=True, note="a 32-bit unsigned seed")


def _num(value: float) -> str:
    """``0.5``, ``1e-06``; whole numbers in full (``4294967296``, not ``4.29497e+09``)."""
    if float(value).is_integer() and abs(value) < 1e16:
        return str(int(value))
    return f"{value:g}"


def bounded(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
            **bounds: Any) -> Any:
    """A dataclass ``field`` with :class:`Bounds` (keyword arguments of ``Bounds``)."""
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={_META_KEY: Bounds(**bounds)})


def field_bounds(cls_or_obj: Any, name: str) -> Optional[Bounds]:
    """The :class:`Bounds` declared for field ``name`` (``None`` when it has none)."""
    for f in dataclasses.fields(cls_or_obj):
        if f.name == name:
            return f.metadata.get(_META_KEY)
    raise KeyError(name)


def validate(obj: Any, prefix: str = "", error: type[Exception] = ValueError) -> None:
    """Check every field of dataclass ``obj`` declared with :func:`bounded`; the first
    bad one raises ``error`` naming ``<prefix>.<field>``, its value and the bounds."""
    for f in dataclasses.fields(obj):
        spec = f.metadata.get(_META_KEY)
        if spec is not None:
            spec.check(f"{prefix}.{f.name}" if prefix else f.name, getattr(obj, f.name), error)


def validate_mapping(values: Any, cls: type, prefix: str, error: type[Exception] = ValueError) -> None:
    """:func:`validate` for a mapping (a Hydra ``DictConfig``) of dataclass ``cls``'s fields,
    recursing into fields whose type is itself a dataclass with bounds (``algo.loss``)."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that does not resolve: no recursion through it
        hints = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        value = values[f.name]
        spec = f.metadata.get(_META_KEY)
        if spec is not None:
            spec.check(f"{prefix}.{f.name}" if prefix else f.name, value, error)
        kind = hints.get(f.name)
        if isinstance(kind, type) and dataclasses.is_dataclass(kind) and hasattr(value, "items"):
            validate_mapping(value, kind, f"{prefix}.{f.name}" if prefix else f.name, error)


def from_mapping(cls: type, value: Any, name: str) -> Any:
    """A ``cls`` dataclass from ``value``: ``None`` gives the defaults, an instance is kept,
    a mapping is checked for unknown fields (named in the error) and passed as keywords."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if not (isinstance(value, dict) or hasattr(value, "items")):
        raise ValueError(f"{name}={value!r} is invalid: expected a {cls.__name__} or a mapping")
    kwargs = dict(value)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(kwargs) - names
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)} in {name}: expected some of {sorted(names)}")
    return cls(**kwargs)


def require(ok: bool, name: str, value: Any, expected: str, error: type[Exception] = ValueError) -> None:
    """A check no declarative bound can say (one field against another): raise ``error``
    with the same message shape as :func:`validate` when ``ok`` is false."""
    if not ok:
        raise error(f"{name}={value!r} is invalid: expected {expected}")
