"""Validated physical parameters shared by every weather model.

Each model's parameters are a frozen dataclass whose fields are declared
with :func:`param`: a default, a unit, a valid range and a one-line meaning.
The same declaration drives validation (an error names the field and the
valid range), the spec parser (:mod:`weather.spec`), and the text of
``adathresh weather --list``, so the three never disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

from sim.scan import InputError


@dataclass(frozen=True)
class Bounds:
    """Valid range of a numeric parameter (``open`` ends exclude the limit)."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        left = "(" if self.low_open else "["
        right = ")" if self.high_open else "]"
        return f"{left}{self.low:g}, {self.high:g}{right}"


def param(
    default,
    unit: str,
    doc: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] = (),
    integer: bool = False,
    aliases: tuple[str, ...] = (),
):
    """A dataclass field carrying its unit, meaning and valid range.

    Parameters
    ----------
    default : float, int or str
        Default value.
    unit : str
        Unit shown to users ("m", "mm/h", "1" for dimensionless).
    doc : str
        One-line meaning.
    low, high, low_open, high_open : float, bool
        Valid range for numbers.
    choices : tuple of str
        Valid values for a word-valued parameter (then the range is unused).
    integer : bool
        The value must be an integer.
    aliases : tuple of str
        Other names accepted by the spec parser (e.g. ``lad`` for ``lad_m2_m3``).
    """
    meta = {
        "unit": unit,
        "doc": doc,
        "bounds": Bounds(low, high, low_open, high_open),
        "choices": choices,
        "integer": integer,
        "aliases": aliases,
    }
    return field(default=default, metadata=meta)


def describe_value(value) -> str:
    """A parameter value as the spec grammar writes it."""
    if isinstance(value, str):
        return value
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:g}"


class ModelParams:
    """Mixin for a model's frozen parameter dataclass: validates on construction.

    Subclasses set ``model`` (the spec name) and ``summary`` (one line), and
    may override :meth:`check` for constraints between fields.
    """

    model: ClassVar[str] = ""
    summary: ClassVar[str] = ""

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _validated(self.model, f, getattr(self, f.name)))
        self.check()

    def check(self) -> None:
        """Constraints involving several fields (raise :class:`InputError`)."""

    def is_identity(self) -> bool:
        """True when these parameters leave every ray unchanged."""
        raise NotImplementedError


def valid_range_text(f) -> str:
    meta = f.metadata
    if meta["choices"]:
        return "one of " + ", ".join(meta["choices"])
    unit = "" if meta["unit"] == "1" else f" {meta['unit']}"
    kind = "integer in " if meta["integer"] else ""
    return f"{kind}{meta['bounds']}{unit}"


def _validated(model: str, f, value):
    meta = f.metadata
    name = f"{model}.{f.name}"
    if meta["choices"]:
        if value not in meta["choices"]:
            raise InputError(f"{name}: {value!r} is not valid; valid: {', '.join(meta['choices'])}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{name}: expected a number in {valid_range_text(f)}, got {value!r}")
    if math.isnan(value):
        raise InputError(f"{name}: NaN is not allowed; valid: {valid_range_text(f)}")
    if meta["integer"]:
        if not float(value).is_integer():
            raise InputError(f"{name}: expected an integer in {valid_range_text(f)}, got {value}")
        value = int(value)
    else:
        value = float(value)
    if not meta["bounds"].contains(value):
        raise InputError(f"{name}: {describe_value(value)} is outside {valid_range_text(f)}")
    return value
