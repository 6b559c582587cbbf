"""The scenario catalogue: named scenarios as data, validated on load.

A *scenario* is a traffic situation (:data:`sim.traffic.SCENARIO_NAMES`, with
its parameters) x a weather spec (:func:`weather.parse_spec`) x a rig x a
duration x seeds, with a readable id such as ``fog-50m-stopped-car-bus``.
The built-in catalogue is ``scenarios/catalog.toml`` (its header comment
describes the format); :func:`load_catalog` reads it and any user catalogue
files (``paths``, or the file the ``ADATHRESH_CATALOG`` environment variable
names) after it.

One TOML entry may name several rigs (``rigs = ["car", "bus"]``, the ego
types of :data:`scenarios.pipeline.RIG_EGO_TYPE`); each rig becomes one
:class:`CatalogEntry` whose id is the entry's id plus ``-<rig>``, and
``by_rig`` overrides fields for one rig. Everything is checked on load by the
validators of the stages themselves (the situation registry, the rig
presets, the weather spec parser, :class:`sim.traffic.TrafficConfig`), and
an error names the file, the entry and the field.

``smoke`` marks the small subset that ``make test`` runs, each with its
``smoke_duration_s`` and ``smoke_seeds``; the full matrix runs ``duration_s``
and ``seeds``.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path

from adathresh.types import InputError
from scenarios.pipeline import RIG_EGO_TYPE, EpisodeSpec
from sim.tracking import TrackerConfig
from sim.traffic import SCENARIO_NAMES, TrafficConfig, make_scenario
from weather import parse_spec

BUILTIN = Path(__file__).with_name("catalog.toml")
ENVIRONMENT = "ADATHRESH_CATALOG"

#: Short rig names (the ego type) used in ids and ``rigs`` -> rig presets (the fleet's;
#: KITTI's recording car, car_1x64, is a calibration setting, not a catalogue rig).
RIGS = {"car": "car_1x32", "van": "van_4x32", "bus": "bus_6x32"}
assert all(RIG_EGO_TYPE[rig] == ego for ego, rig in RIGS.items())

_ID = re.compile(r"[a-z0-9][a-z0-9.]*(-[a-z0-9.]+)*")
_TRAFFIC_FIELDS = tuple(f.name for f in fields(TrafficConfig) if f.name != "duration_s")


@dataclass(frozen=True)
class CatalogEntry:
    """One scenario of the catalogue, for one rig; validated on construction.

    Attributes
    ----------
    id : str
        Lower case, digits, dots and single dashes (``fog-50m-stopped-car-bus``).
    description : str
        One line.
    situation : str
        A traffic situation (:data:`sim.traffic.SCENARIO_NAMES`).
    params : tuple of (str, value)
        The situation's parameters, sorted by name.
    weather : str
        A weather spec or preset (``clear`` for none).
    rig : str
        A rig preset (``car_1x32``, ``bus_6x32``, ...).
    duration_s : float
        Simulated time of an episode of the full matrix, s.
    seeds : tuple of int
        Seeds of the full matrix.
    smoke : bool
        In the smoke subset ``make test`` runs.
    smoke_duration_s : float
        Simulated time of a smoke episode, s.
    smoke_seeds : tuple of int
        Seeds of the smoke matrix.
    traffic : tuple of (str, value)
        Fields of :class:`sim.traffic.TrafficConfig` (not its duration).
    conditions : tuple of str
        The conditions ``adathresh estimate`` draws, with their densities
        (:meth:`scenarios.conditions.Prior.parse`: ``NAME`` for the default,
        ``NAME=FAMILY:...:LOW:HIGH``); the entry's own values stay those of
        every other command.
    """

    id: str
    description: str
    situation: str = "highway-traffic"
    params: tuple = ()
    weather: str = "clear"
    rig: str = "car_1x32"
    duration_s: float = 20.0
    seeds: tuple = (0,)
    smoke: bool = False
    smoke_duration_s: float = 8.0
    smoke_seeds: tuple = (0,)
    traffic: tuple = ()
    conditions: tuple = ()

    def __post_init__(self):
        if not isinstance(self.id, str) or not _ID.fullmatch(self.id):
            raise InputError(
                f"scenario id: {self.id!r} must be lower-case letters, digits and dots "
                "joined by single dashes"
            )
        try:
            self._validate()
        except InputError as exc:
            raise InputError(f"scenario {self.id}: {exc}") from None

    def _validate(self) -> None:
        put = object.__setattr__
        if not isinstance(self.description, str) or not self.description.strip():
            raise InputError("description: must be a non-empty line of text")
        if "\n" in self.description:
            raise InputError("description: must be one line")
        if self.situation not in SCENARIO_NAMES:
            raise InputError(
                f"situation: unknown {self.situation!r}; valid: {', '.join(SCENARIO_NAMES)}"
            )
        put(self, "params", _pairs("params", self.params))
        try:
            make_scenario(self.situation, **dict(self.params))
        except InputError as exc:
            raise InputError(f"params: {exc}") from None
        if not isinstance(self.weather, str):
            raise InputError(f"weather: expected a spec such as fog-50m, got {self.weather!r}")
        try:
            parse_spec(self.weather)
        except InputError as exc:
            raise InputError(f"weather: {exc}") from None
        if self.rig not in RIG_EGO_TYPE:
            raise InputError(f"rig: unknown {self.rig!r}; valid: {', '.join(RIG_EGO_TYPE)}")
        if not isinstance(self.smoke, bool):
            raise InputError(f"smoke: must be true or false, got {self.smoke!r}")
        for name in ("seeds", "smoke_seeds"):
            put(self, name, _seeds(name, getattr(self, name)))
        put(self, "traffic", _pairs("traffic", self.traffic))
        if unknown := sorted(set(dict(self.traffic)) - set(_TRAFFIC_FIELDS)):
            raise InputError(
                f"traffic: unknown field(s) {', '.join(unknown)}; valid: "
                f"{', '.join(_TRAFFIC_FIELDS)} (the duration is the entry's duration_s)"
            )
        try:
            TrafficConfig(**dict(self.traffic))
        except InputError as exc:
            raise InputError(f"traffic: {exc}") from None
        put(self, "conditions", _conditions(self.conditions))
        for name in ("duration_s", "smoke_duration_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(f"{name}: must be a number of seconds, got {value!r}")
            put(self, name, float(value))
            try:
                EpisodeSpec(duration_s=float(value))
                self.traffic_config(float(value))
            except InputError as exc:
                text = str(exc)
                raise InputError(text if text.startswith(name) else f"{name}: {text}") from None

    # ------------------------------------------------------------ episodes
    @property
    def ego_type(self) -> str:
        """The rig's vehicle (``car``, ``van``, ``bus``): the id's last word."""
        return RIG_EGO_TYPE[self.rig]

    def traffic_config(self, duration_s: float | None = None) -> TrafficConfig:
        """The traffic stage's configuration, running ``duration_s`` (default the entry's)."""
        duration = self.duration_s if duration_s is None else duration_s
        return TrafficConfig(**dict(self.traffic), duration_s=duration)

    def spec(
        self,
        filter: str,
        seed: int,
        smoke: bool = False,
        detector: str = "mock",
        tracker: TrackerConfig | None = None,
        stack: str = "production",
    ) -> EpisodeSpec:
        """The episode of this scenario under ``filter`` with ``seed``.

        Parameters
        ----------
        filter : str
            ``paper``, ``single:X``, a parameter file, or ``oracle``.
        seed : int
        smoke : bool
            Run ``smoke_duration_s`` instead of ``duration_s``.
        detector : str
            See :class:`scenarios.pipeline.EpisodeSpec`.
        tracker : TrackerConfig, optional
            The tracker (default: the stack's).
        stack : str
            The stack after the filter (:data:`sim.control.STACKS`).
        """
        duration = self.smoke_duration_s if smoke else self.duration_s
        return EpisodeSpec(
            scenario=self.id,
            situation=self.situation,
            situation_params=self.params,
            rig=self.rig,
            weather=self.weather,
            filter=filter,
            seed=seed,
            duration_s=duration,
            detector=detector,
            traffic=self.traffic_config(duration),
            tracker=tracker,
            stack=stack,
        )

    def specs(self, filters: Sequence[str], smoke: bool = False, **kwargs) -> list[EpisodeSpec]:
        """Every episode of the entry (its seeds, or its smoke seeds) under each filter."""
        seeds = self.smoke_seeds if smoke else self.seeds
        return [self.spec(f, s, smoke, **kwargs) for f in filters for s in seeds]

    def with_changes(self, **changes) -> CatalogEntry:
        """A copy with fields replaced (validated again); ``traffic`` entries merge."""
        if "traffic" in changes:
            changes["traffic"] = {**dict(self.traffic), **dict(changes["traffic"])}
        return replace(self, **changes)

    # ------------------------------------------------------------ as text
    def to_toml(self) -> str:
        """The entry as a ``[[scenario]]`` table of a catalogue file (for one rig)."""
        suffix = f"-{self.ego_type}"
        if not self.id.endswith(suffix) or self.id == suffix[1:]:
            raise InputError(f"scenario {self.id}: a catalogue id ends with its rig, {suffix}")
        values = {
            "id": self.id[: -len(suffix)],
            "description": self.description,
            "situation": self.situation,
            "params": {k: _thawed(v) for k, v in self.params},
            "weather": self.weather,
            "rigs": [self.ego_type],
            "duration_s": self.duration_s,
            "seeds": list(self.seeds),
            "smoke": self.smoke,
            "smoke_duration_s": self.smoke_duration_s,
            "smoke_seeds": list(self.smoke_seeds),
            "traffic": {k: _thawed(v) for k, v in self.traffic},
            "conditions": list(self.conditions),
        }
        body = [f"{key} = {_toml_value(v)}" for key, v in values.items() if v not in ({}, [])]
        return "\n".join(["[[scenario]]", *body]) + "\n"


def _frozen(value):
    """A value with its nested tables as sorted (key, value) pairs and its arrays as
    tuples: hashable, and equal however a file wrote it."""
    if isinstance(value, Mapping):
        return tuple(sorted(((k, _frozen(v)) for k, v in value.items()), key=lambda kv: kv[0]))
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    return value


def _thawed(value):
    """:func:`_frozen`'s (key, value) pairs as a table again, for a file."""
    if (
        isinstance(value, tuple)
        and value
        and all(isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str) for v in value)
    ):
        return {k: _thawed(v) for k, v in value}
    return list(value) if isinstance(value, tuple) else value


def _pairs(name: str, value) -> tuple:
    """A table (or its pairs) as sorted (key, value) pairs: hashable and frozen."""
    if isinstance(value, Mapping):
        items = value.items()
    else:
        try:
            items = [(k, v) for k, v in value]
        except (TypeError, ValueError):
            raise InputError(f"{name}: expected a table of name = value, got {value!r}") from None
    out = []
    for key, v in items:
        if not isinstance(key, str):
            raise InputError(f"{name}: keys must be names, got {key!r}")
        out.append((key, _frozen(v)))
    return tuple(sorted(out, key=lambda kv: kv[0]))


def _conditions(value) -> tuple[str, ...]:
    """A list of condition texts, each a valid :class:`scenarios.conditions.Prior`."""
    from scenarios.conditions import Prior

    if isinstance(value, str) or not isinstance(value, list | tuple):
        raise InputError(
            f"conditions: expected a list of NAME[=FAMILY:...:LOW:HIGH], got {value!r}"
        )
    names = []
    for text in value:
        if not isinstance(text, str):
            raise InputError(f"conditions: expected text, got {text!r}")
        names.append(Prior.parse(text).name)
    if len(set(names)) != len(names):
        raise InputError(f"conditions: a condition named twice in {list(value)}")
    return tuple(value)


def _seeds(name: str, value) -> tuple[int, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise InputError(f"{name}: expected a list of seeds such as [0, 1, 2], got {value!r}")
    seeds = tuple(value)
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
    if not seeds or bad:
        raise InputError(f"{name}: expected a non-empty list of integers >= 0, got {list(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise InputError(f"{name}: seeds repeat in {list(seeds)}")
    return seeds


def _toml_value(value) -> str:
    """A value of an entry as TOML (strings, booleans, numbers, lists, inline tables)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            raise InputError("a catalogue value cannot be NaN")
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise InputError(f"a catalogue value must be text, a number or a list, got {value!r}")


# ------------------------------------------------------------------ files
#: Keys of a ``[[scenario]]`` table; ``[defaults]`` may set the shared ones.
ENTRY_KEYS = (
    "id",
    "description",
    "situation",
    "params",
    "weather",
    "rigs",
    "duration_s",
    "seeds",
    "smoke",
    "smoke_duration_s",
    "smoke_seeds",
    "traffic",
    "conditions",
    "by_rig",
)
_DEFAULT_KEYS = tuple(k for k in ENTRY_KEYS if k not in ("id", "description", "by_rig"))
_RIG_KEYS = ("description", *(k for k in _DEFAULT_KEYS if k != "rigs"))


def _check_keys(table, valid: Sequence[str], where: str) -> dict:
    if not isinstance(table, dict):
        raise InputError(f"{where}: expected a table, got {table!r}")
    if unknown := sorted(set(table) - set(valid)):
        raise InputError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(valid)}")
    return table


def _expand(table: dict, defaults: dict, where: str) -> list[CatalogEntry]:
    """The entries (one per rig) of one ``[[scenario]]`` table."""
    if isinstance(table, dict) and isinstance(table.get("id"), str):
        where = f"{where} ({table['id']!r})"
    table = _check_keys(table, ENTRY_KEYS, where)
    for key in ("id", "description"):
        if key not in table:
            raise InputError(f"{where}: missing key {key}")
    base = table["id"]
    merged = {**defaults, **table}
    rigs = merged.pop("rigs", ["car"])
    by_rig = merged.pop("by_rig", {})
    if not isinstance(rigs, list) or not rigs or len(set(map(str, rigs))) != len(rigs):
        raise InputError(f"{where}: rigs: expected a list of distinct rigs, got {rigs!r}")
    _check_keys(by_rig, list(RIGS), f"{where}: by_rig")
    if stray := sorted(set(by_rig) - set(rigs)):
        raise InputError(f"{where}: by_rig: {', '.join(stray)} not in rigs {rigs}")
    out = []
    for rig in rigs:
        if rig not in RIGS:
            raise InputError(f"{where}: rigs: unknown rig {rig!r}; valid: {', '.join(RIGS)}")
        overrides = _check_keys(by_rig.get(rig, {}), _RIG_KEYS, f"{where}: by_rig.{rig}")
        values = {**merged, **overrides, "id": f"{base}-{rig}", "rig": RIGS[rig]}
        try:
            out.append(CatalogEntry(**values))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return out


def parse_catalog(text: str, source: str = "catalogue") -> list[CatalogEntry]:
    """The entries of a catalogue file's text; errors name ``source``, the entry and the field."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: {exc}") from None
    _check_keys(doc, ("defaults", "scenario"), source)
    defaults = _check_keys(doc.get("defaults", {}), _DEFAULT_KEYS, f"{source}: [defaults]")
    tables = doc.get("scenario", [])
    if not isinstance(tables, list):
        raise InputError(f"{source}: scenario: expected [[scenario]] tables")
    entries = []
    for i, table in enumerate(tables):
        entries.extend(_expand(table, defaults, f"{source}: scenario #{i + 1}"))
    try:
        Catalog(tuple(entries))
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    return entries


@dataclass(frozen=True)
class Catalog:
    """Validated entries with unique ids, in file order."""

    entries: tuple[CatalogEntry, ...]

    def __post_init__(self):
        seen: set[str] = set()
        for entry in self.entries:
            if entry.id in seen:
                raise InputError(f"catalogue: scenario id {entry.id!r} appears more than once")
            seen.add(entry.id)

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self):
        return iter(self.entries)

    def __contains__(self, scenario_id: str) -> bool:
        return any(e.id == scenario_id for e in self.entries)

    @property
    def ids(self) -> list[str]:
        return [e.id for e in self.entries]

    def get(self, scenario_id: str) -> CatalogEntry:
        """The entry with ``scenario_id``; an unknown id suggests near ones."""
        for entry in self.entries:
            if entry.id == scenario_id:
                return entry
        near = difflib.get_close_matches(scenario_id, self.ids, n=4)
        hint = f"; did you mean {', '.join(near)}?" if near else ""
        raise InputError(
            f"scenario: {scenario_id!r} is neither a catalogue id nor a situation "
            f"({', '.join(SCENARIO_NAMES)}){hint} (`adathresh scenarios` lists the ids)"
        )

    def smoke(self) -> list[CatalogEntry]:
        """The smoke subset."""
        return [e for e in self.entries if e.smoke]

    def resolve(self, name: str) -> CatalogEntry:
        """A catalogue id's entry, or a bare situation as an entry of the defaults.

        A bare situation (``stopped-car``) runs with the fields' defaults:
        clear air, the car rig, 20 s, seed 0, default traffic.
        """
        if name in SCENARIO_NAMES:
            return CatalogEntry(id=name, description=f"the {name} situation", situation=name)
        return self.get(name)


def catalog_paths(paths: Sequence[str | os.PathLike] | None = None) -> list[Path]:
    """The built-in file, then ``paths`` (default: the file ``$ADATHRESH_CATALOG`` names)."""
    if paths is None:
        paths = [os.environ[ENVIRONMENT]] if os.environ.get(ENVIRONMENT) else []
    return [BUILTIN, *(Path(p) for p in paths)]


def read_catalog_file(path: str | os.PathLike) -> list[CatalogEntry]:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such catalogue file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None
    return parse_catalog(text, str(path))


def load_catalog(paths: Sequence[str | os.PathLike] | None = None) -> Catalog:
    """The built-in catalogue and the user files after it (see :func:`catalog_paths`)."""
    entries = [e for p in catalog_paths(paths) for e in read_catalog_file(p)]
    return Catalog(tuple(entries))


def append_entries(path: str | os.PathLike, entries: Sequence[CatalogEntry]) -> Path:
    """Append ``entries`` to the catalogue file ``path`` (created if missing), atomically.

    The file's text is kept as it is (comments included) and the new tables
    go at its end; the result must load, and its ids must clash neither with
    each other nor with the built-in catalogue's.
    """
    from adathresh.atomic import write_file_atomic

    path = Path(path)
    old = path.read_text() if path.exists() else ""
    new = old.rstrip("\n") + ("\n\n" if old.strip() else "")
    new += "\n".join(e.to_toml() for e in entries)
    mine = parse_catalog(new, str(path))
    builtin = () if path.resolve() == BUILTIN.resolve() else tuple(read_catalog_file(BUILTIN))
    Catalog(builtin + tuple(mine))

    def write(tmp):
        Path(tmp).write_text(new)

    write_file_atomic(path, write)
    return path
