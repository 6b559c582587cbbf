"""Weather specs: parse, validate, describe, and apply them to a sweep.

Grammar (``adathresh weather --list`` prints the models and presets)::

    spec    := "clear" | term ("+" term)*
    term    := (model | preset) [":" setting ("," setting)*]
    setting := parameter "=" value

e.g. ``fog:visibility_m=50+vegetation:lad=2.0`` or ``rain-25mmh+vegetation-dense``.
A model named without settings takes its defaults; a preset that names one
model may be followed by settings that override it. Each model appears at
most once. Unknown models, presets or parameters are errors listing the
valid ones; values are validated against the ranges in ``--list`` (NaN,
visibility <= 0, negative rates are errors).

Effects run in a fixed physical order whatever the order in the text:
vegetation (geometry in the scene), fog, rain, snow (the medium), noise (the
sensor). Each effect draws from its own random stream, a child of the
caller's seed keyed by the effect's *name* (not its position), so changing
or adding one effect never changes another effect's random numbers.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from sim.lidar_data import SOURCE_NAMES, InputError, RangeImage, SensorCalibration
from weather import fog, noise, rain, snow, vegetation
from weather.context import WeatherContext
from weather.params import ModelParams, describe_value, parameter_table, parse_settings
from weather.returns import EffectReport, Returns, source_counts


class Model(NamedTuple):
    params: type[ModelParams]
    transform: object  # (returns, image, params, rng, context) -> Returns


#: Models in the order they act on a sweep.
MODELS: dict[str, Model] = {
    "vegetation": Model(vegetation.VegetationParams, vegetation.transform),
    "fog": Model(fog.FogParams, fog.transform),
    "rain": Model(rain.RainParams, rain.transform),
    "snow": Model(snow.SnowParams, snow.transform),
    "noise": Model(noise.NoiseParams, noise.transform),
}


class Preset(NamedTuple):
    text: str
    description: str


PRESETS: dict[str, Preset] = {
    "fog-300m": Preset("fog:visibility_m=300", "light fog, visibility 300 m"),
    "fog-100m": Preset("fog:visibility_m=100", "moderate fog, visibility 100 m"),
    "fog-50m": Preset("fog:visibility_m=50", "dense fog, visibility 50 m"),
    "fog-25m": Preset("fog:visibility_m=25", "very dense fog, visibility 25 m"),
    "rain-2.5mmh": Preset("rain:rate_mm_h=2.5", "light-to-moderate rain, 2.5 mm/h"),
    "rain-10mmh": Preset("rain:rate_mm_h=10", "moderate-to-heavy rain, 10 mm/h"),
    "rain-25mmh": Preset("rain:rate_mm_h=25", "heavy rain, 25 mm/h"),
    "rain-50mmh": Preset("rain:rate_mm_h=50", "very heavy rain, 50 mm/h"),
    "snow-0.5mmh": Preset("snow:rate_mm_h=0.5", "light snowfall, 0.5 mm/h water equivalent"),
    "snow-1.5mmh": Preset("snow:rate_mm_h=1.5", "moderate snowfall, 1.5 mm/h water equivalent"),
    "snow-2.5mmh": Preset("snow:rate_mm_h=2.5", "heavy snowfall, 2.5 mm/h water equivalent"),
    "vegetation-sparse": Preset(
        "vegetation:lad_m2_m3=1,density_per_100m=3,hedge_fraction=0.1",
        "sparse roadside bushes: 3 per 100 m per edge, LAD 1 m^2/m^3",
    ),
    "vegetation-dense": Preset(
        "vegetation:lad_m2_m3=3,density_per_100m=12,hedge_fraction=0.3",
        "dense bushes and hedges: 12 per 100 m per edge, LAD 3 m^2/m^3",
    ),
    "sensor-faults": Preset(
        "noise:range_sigma_m=0.03,dropout_fraction=0.02,dead_beam=7,crosstalk_fraction=0.001",
        "a degraded sensor: 3 cm extra noise, 2 % dropout, beam 7 dead, 0.1 % crosstalk",
    ),
    "fog-bushes": Preset(
        "fog-50m+vegetation-dense", "the paper's field case: dense fog and bushes"
    ),
    "storm": Preset(
        "rain:rate_mm_h=50,spray_visibility_m=15+vegetation-dense+sensor-faults",
        "heavy combined: 50 mm/h rain with road spray, dense bushes, a degraded sensor",
    ),
}

CLEAR = "clear"


@dataclass(frozen=True)
class WeatherSpec:
    """A validated combination of weather effects (None = effect absent)."""

    vegetation: vegetation.VegetationParams | None = None
    fog: fog.FogParams | None = None
    rain: rain.RainParams | None = None
    snow: snow.SnowParams | None = None
    noise: noise.NoiseParams | None = None

    def __post_init__(self):
        for name, model in MODELS.items():
            value = getattr(self, name)
            if value is not None and not isinstance(value, model.params):
                raise InputError(f"{name}: expected {model.params.__name__} or None")

    def effects(self) -> list[tuple[str, ModelParams]]:
        """(name, params) of the present effects, in the order they act."""
        return [(n, getattr(self, n)) for n in MODELS if getattr(self, n) is not None]

    @property
    def is_clear(self) -> bool:
        return all(p.is_identity() for _, p in self.effects())

    @property
    def atmospheric_extinction_per_m(self) -> float:
        """Extinction of the air itself at 905 nm, 1/m: fog's, rain's and snow's, summed
        (vegetation and road spray are local volumes, not the air the sensors look through)."""
        return sum(p.extinction_per_m for p in (self.fog, self.rain, self.snow) if p is not None)

    @property
    def visibility_m(self) -> float:
        """Meteorological visibility of the air (:attr:`atmospheric_extinction_per_m`,
        Koschmieder), m; infinite in clear air."""
        return fog.visibility_m(self.atmospheric_extinction_per_m)

    def __str__(self) -> str:
        return self.text()

    def text(self, full: bool = False) -> str:
        """The spec in the grammar :func:`parse_spec` reads: only the settings that
        differ from the defaults, or with ``full`` every parameter of every effect."""
        terms = []
        for name, params in self.effects():
            defaults = type(params)()
            settings = [
                f"{f.name}={describe_value(getattr(params, f.name))}"
                for f in fields(params)
                if full or getattr(params, f.name) != getattr(defaults, f.name)
            ]
            terms.append(name + (":" + ",".join(settings) if settings else ""))
        return "+".join(terms) or CLEAR


def _parse_settings(cls, text: str, where: str) -> dict:
    return parse_settings(cls, text.split(","), cls.model, where)


def _parse_term(term: str, where: str) -> list[tuple[str, ModelParams]]:
    head, sep, tail = (part.strip() for part in term.partition(":"))
    if head in MODELS:
        cls = MODELS[head].params
        return [(head, cls(**(_parse_settings(cls, tail, where) if sep else {})))]
    if head in PRESETS:
        expanded = _parse_terms(PRESETS[head].text)
        if not sep:
            return expanded
        if len(expanded) != 1:
            raise InputError(
                f"{where}: preset {head!r} combines several models; it takes no settings"
            )
        name, base = expanded[0]
        cls = type(base)
        values = {f.name: getattr(base, f.name) for f in fields(base)}
        return [(name, cls(**{**values, **_parse_settings(cls, tail, where)}))]
    raise InputError(
        f"{where}: unknown weather model or preset {head!r}; models: {', '.join(MODELS)}; "
        f"presets: {', '.join(PRESETS)}; or {CLEAR!r}"
    )


def _parse_terms(text: str) -> list[tuple[str, ModelParams]]:
    effects = []
    for term in text.split("+"):
        where = f"weather spec {text!r}"
        if not term.strip():
            raise InputError(f"{where}: empty term (check the '+' signs)")
        effects.extend(_parse_term(term.strip(), where))
    return effects


def parse_spec(text: str) -> WeatherSpec:
    """Parse and validate a weather spec (see the module docstring for the grammar).

    Raises
    ------
    InputError
        Naming the term, the field and the valid values or range.
    """
    if not isinstance(text, str):
        raise InputError(f"weather spec: expected text, got {type(text).__name__}")
    if text.strip() in ("", CLEAR):
        return WeatherSpec()
    if CLEAR in (t.strip() for t in text.split("+")):
        raise InputError(f"weather spec {text!r}: {CLEAR!r} cannot be combined with effects")
    chosen: dict[str, ModelParams] = {}
    for name, params in _parse_terms(text):
        if name in chosen:
            raise InputError(f"weather spec {text!r}: {name} appears more than once")
        chosen[name] = params
    return WeatherSpec(**chosen)


def describe_models() -> str:
    """The text of ``adathresh weather --list``: models, parameters, presets, calibration."""
    lines = [
        "Weather spec: effects joined by '+', each 'model[:parameter=value,...]' or a preset",
        "(a single-model preset takes ':parameter=value' overrides); 'clear' (the default) has",
        "no effect. Example: fog:visibility_m=50+vegetation:lad=2.0",
        "",
    ]
    for name, model in MODELS.items():
        lines += [f"{name}: {model.params.summary}", *parameter_table(model.params), ""]
    lines.append("presets:")
    width = max(map(len, PRESETS))
    lines.extend(
        f"  {k.ljust(width)}  {p.text}\n  {''.ljust(width)}  ({p.description})"
        for k, p in PRESETS.items()
    )
    rows = SensorCalibration().describe()
    header = ("parameter", "unit", "default", "valid", "meaning")
    widths = [max(len(r[k]) for r in (header, *rows)) for k in range(4)]
    lines += [
        "",
        "sensor calibration (the sensor model's, carried by every range image; not part of a",
        "spec): mean power p = reflectivity x backscatter x T^2 / R^2; a pulse is detected",
        "when p times a log-normal fluctuation reaches reference_reflectivity /",
        "reference_range_m^2; intensity = intensity_scale (p min(R, normalisation_range_m)^2)",
        "^ intensity_exponent, 0 below intensity_floor. Every weather return uses the same.",
        *(
            "  " + "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
            for r in (header, *rows)
        ),
    ]
    return "\n".join(lines) + "\n"


def effect_seed(root: np.random.SeedSequence, name: str) -> np.random.SeedSequence:
    """The child seed of effect ``name``: keyed by the name, not the effect's position."""
    key = zlib.crc32(name.encode("utf-8"))
    return np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, key))


def _root_seed(seed) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        # One draw from the caller's stream: successive calls get fresh weather.
        return np.random.SeedSequence(seed.integers(0, 2**63, size=4).tolist())
    raise InputError(
        f"apply_weather: expected a numpy Generator or SeedSequence, got {type(seed).__name__}"
    )


@dataclass(frozen=True)
class WeatherResult:
    """A weathered sweep and what every effect did to it.

    Attributes
    ----------
    image : RangeImage
        The new sweep.
    reports : tuple of EffectReport
        One per effect, in the order they acted.
    before, after : dict of str to int
        Returns per source before and after all effects.
    """

    image: RangeImage
    reports: tuple[EffectReport, ...]
    before: dict[str, int]
    after: dict[str, int]

    def to_dict(self) -> dict:
        return {
            "before": self.before,
            "after": self.after,
            "effects": [r.to_dict() for r in self.reports],
        }


def apply_weather(
    image: RangeImage,
    spec: WeatherSpec | str,
    seed: np.random.Generator | np.random.SeedSequence,
    context: WeatherContext,
) -> WeatherResult:
    """Apply every effect of ``spec`` to one sweep.

    Parameters
    ----------
    image : RangeImage
        The clear-weather sweep (not modified).
    spec : WeatherSpec or str
        A spec or its text (parsed with :func:`parse_spec`).
    seed : numpy.random.Generator or numpy.random.SeedSequence
        Root of the per-effect streams (a Generator is advanced by one draw).
    context : WeatherContext
        Sensor calibration, pose, vegetation volumes, vehicles.

    Returns
    -------
    WeatherResult
    """
    if not isinstance(image, RangeImage):
        raise InputError("apply_weather: image must be a sim.lidar_data.RangeImage")
    if isinstance(spec, str):
        spec = parse_spec(spec)
    if not isinstance(spec, WeatherSpec):
        raise InputError("apply_weather: spec must be a WeatherSpec or its text")
    if not isinstance(context, WeatherContext):
        raise InputError("apply_weather: context must be a weather.context.WeatherContext")
    root = _root_seed(seed)
    returns = Returns.of(image)
    counts = source_counts(image.source)
    before = counts
    reports = []
    for name, params in spec.effects():
        rng = np.random.default_rng(effect_seed(root, name))
        after = MODELS[name].transform(returns, image, params, rng, context)
        report = EffectReport.between(name, returns.source, after.source, counts)
        reports.append(report)
        returns, counts = after, report.after_counts
    return WeatherResult(returns.into_image(image), tuple(reports), _named(before), _named(counts))


def _named(counts: np.ndarray) -> dict[str, int]:
    return {SOURCE_NAMES[k]: int(c) for k, c in enumerate(counts) if c}
