"""Parameters declared once: default, unit, valid range and meaning in one ``param()``.

A configuration class is a frozen dataclass whose fields are declared with
:func:`param`. The same declaration then drives

* validation (:func:`validate_fields`): an error names the field and its
  valid range, a typo cannot pass silently;
* parsing of ``KEY=VALUE`` text from the command line (:func:`parse_value`);
* the help text (:func:`parameter_table`), so that help, parser and
  validation never disagree.

A value that is not a configuration field (a function's argument, a field
of a record) is checked by :func:`checked_number` with the same rules and
messages.

Weather models (``weather.params``) and traffic situations
(``sim.traffic.situations``) are declared this way. The module imports no
numpy, so that ``adathresh --help`` can list every parameter instantly.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields

from adathresh.errors import InputError

NONE_TEXT = "none"
"""How an optional parameter is switched off on the command line."""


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
    boolean: bool = False,
    optional: bool = False,
    aliases: tuple[str, ...] = (),
):
    """A dataclass field carrying its unit, meaning and valid range.

    Parameters
    ----------
    default : float, int, str, bool or None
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
    boolean : bool
        The value is True or False.
    optional : bool
        None is allowed (written ``none`` on the command line): the feature is off.
    aliases : tuple of str
        Other names accepted by parsers (e.g. ``lad`` for ``lad_m2_m3``).
    """
    meta = {
        "unit": unit,
        "doc": doc,
        "bounds": Bounds(low, high, low_open, high_open),
        "choices": choices,
        "integer": integer,
        "boolean": boolean,
        "optional": optional,
        "aliases": aliases,
    }
    return field(default=default, metadata=meta)


def declared(cls) -> tuple:
    """The fields of ``cls`` declared with :func:`param`, in order."""
    return tuple(f for f in fields(cls) if "bounds" in f.metadata)


def describe_value(value) -> str:
    """A parameter value as the command line writes it."""
    if value is None:
        return NONE_TEXT
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return value
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:g}"


def valid_range_text(f) -> str:
    meta = f.metadata
    if meta["choices"]:
        text = "one of " + ", ".join(meta["choices"])
    elif meta["boolean"]:
        text = "true or false"
    else:
        unit = "" if meta["unit"] == "1" else f" {meta['unit']}"
        kind = "integer in " if meta["integer"] else ""
        text = f"{kind}{meta['bounds']}{unit}"
    return text + (f" or {NONE_TEXT}" if meta["optional"] else "")


def validated(name: str, f, value):
    """``value`` checked against the declaration of field ``f``.

    Parameters
    ----------
    name : str
        How errors name the parameter (e.g. ``fog.visibility_m``).
    f : dataclasses.Field
        A field declared with :func:`param`.
    value
        The value to check.

    Returns
    -------
    The value, as int or float for numbers.

    Raises
    ------
    InputError
        Naming ``name`` and the valid values or range.
    """
    meta = f.metadata
    if value is None and meta["optional"]:
        return None
    if meta["choices"]:
        if value not in meta["choices"]:
            raise InputError(f"{name}: {value!r} is not valid; valid: {', '.join(meta['choices'])}")
        return value
    if meta["boolean"]:
        if not isinstance(value, bool):
            raise InputError(f"{name}: expected true or false, got {value!r}")
        return value
    return _number(name, value, meta["bounds"], meta["integer"], valid_range_text(f))


def checked_number(
    name: str,
    value,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
):
    """``value`` as a finite float (an int with ``integer``) within the bounds.

    Parameters
    ----------
    name : str
        How errors name the value (``"ego_speed_mps"``, ``"EpisodeRecord.seed"``).
    value : real
        Bools, strings, NaN and infinities are rejected.
    low, high, low_open, high_open, integer
        As :func:`param` declares them.

    Raises
    ------
    InputError
        Naming ``name`` and the valid range.
    """
    bounds = Bounds(low, high, low_open, high_open)
    valid = f"{'integer in ' if integer else ''}{bounds}"
    if isinstance(value, numbers.Real) and math.isinf(value):
        raise InputError(f"{name}: {value} is not allowed; valid: {valid}")
    return _number(name, value, bounds, integer, valid)


def _number(name: str, value, bounds: Bounds, integer: bool, valid: str):
    """:func:`validated` of a number: ``value`` as an int or float within ``bounds``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name}: expected a number in {valid}, got {value!r}")
    if math.isnan(value):
        raise InputError(f"{name}: NaN is not allowed; valid: {valid}")
    if integer:
        if not float(value).is_integer():
            raise InputError(f"{name}: expected an integer in {valid}, got {value}")
        value = int(value)
    else:
        value = float(value)
    if not bounds.contains(value):
        raise InputError(f"{name}: {describe_value(value)} is outside {valid}")
    return value


def validate_fields(obj, owner: str = "") -> None:
    """Validate every :func:`param` field of a frozen dataclass instance in place.

    Errors name the field as ``owner.field`` (or ``field`` without an owner).
    """
    for f in declared(type(obj)):
        name = f"{owner}.{f.name}" if owner else f.name
        object.__setattr__(obj, f.name, validated(name, f, getattr(obj, f.name)))


def parse_value(name: str, f, text: str):
    """Command-line text for field ``f`` as its type (not yet range-checked).

    Raises
    ------
    InputError
        When a number or a boolean is expected and ``text`` is none.
    """
    meta = f.metadata
    if meta["optional"] and text.strip().lower() == NONE_TEXT:
        return None
    if meta["choices"]:
        return text
    if meta["boolean"]:
        words = {"true": True, "false": False}
        if text.strip().lower() not in words:
            raise InputError(f"{name} needs true or false, got {text!r}")
        return words[text.strip().lower()]
    try:
        return int(text) if meta["integer"] else float(text)
    except ValueError:
        raise InputError(f"{name} needs a number in {valid_range_text(f)}, got {text!r}") from None


def parameter_names(cls) -> dict[str, str]:
    """Accepted names of ``cls``'s parameters (canonical and aliases) -> field name."""
    names = {}
    for f in declared(cls):
        names[f.name] = f.name
        names.update({a: f.name for a in f.metadata["aliases"]})
    return names


def valid_parameters(cls) -> str:
    """The parameters of ``cls`` with their aliases, for error messages."""
    return (
        ", ".join(
            f.name + (f" ({', '.join(f.metadata['aliases'])})" if f.metadata["aliases"] else "")
            for f in declared(cls)
        )
        or "(none)"
    )


def parse_settings(cls, items, owner: str, where: str) -> dict:
    """``name=value`` texts as ``{field: typed value}`` for ``cls`` (validated when it is built).

    Parameters
    ----------
    cls : type
        A dataclass declared with :func:`param`.
    items : iterable of str
        ``name=value`` texts; a name may be an alias.
    owner : str
        How errors name the class (``fog``, ``stopped-car``).
    where : str
        Where the texts came from, the start of every error message.

    Raises
    ------
    InputError
        On a malformed item, an unknown or repeated name, or a malformed value.
    """
    names = parameter_names(cls)
    fields_by_name = {f.name: f for f in declared(cls)}
    settings = {}
    for item in items:
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not key or not value:
            raise InputError(f"{where}: expected name=value, got {item.strip()!r}")
        if key not in names:
            raise InputError(
                f"{where}: {owner} has no parameter {key!r}; valid: {valid_parameters(cls)}"
            )
        name = names[key]
        if name in settings:
            raise InputError(f"{where}: {owner}.{name} is set twice")
        settings[name] = parse_value(f"{where}: {owner}.{name}", fields_by_name[name], value)
    return settings


def parameter_table(cls, indent: str = "  ") -> list[str]:
    """Aligned lines of the parameters of ``cls``: name, unit, default, valid range, meaning."""
    rows = []
    for f in declared(cls):
        aliases = f.metadata["aliases"]
        label = f.name + (f" ({', '.join(aliases)})" if aliases else "")
        unit = "" if f.metadata["unit"] == "1" else f.metadata["unit"]
        rows.append(
            (label, unit, describe_value(f.default), valid_range_text(f), f.metadata["doc"])
        )
    header = ("parameter", "unit", "default", "valid", "meaning")
    widths = [max(len(r[k]) for r in (header, *rows)) for k in range(4)]
    return [
        indent + "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
        for r in (header, *rows)
    ]
