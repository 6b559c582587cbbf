"""Specs: parsing, presets, --list text, composition, bookkeeping, streams, bad input."""

import math

import numpy as np
import pytest

from sim.lidar_data import SOURCE_NAMES, InputError, Source
from tests.weather.conftest import assert_same_returns
from weather import MODELS, PRESETS, WeatherContext, apply_weather, describe_models, parse_spec
from weather.fog import FogParams
from weather.spec import WeatherSpec, effect_seed

ZERO = (
    "fog:visibility_m=inf+rain:rate_mm_h=0+snow:rate_mm_h=0+vegetation:lad=0"
    "+noise:range_sigma_m=0,dropout_fraction=0"
)


def test_parses_the_issue_example_and_aliases():
    spec = parse_spec("fog:visibility_m=50+vegetation:lad=2.0")
    assert spec.fog.visibility_m == 50.0 and spec.vegetation.lad_m2_m3 == 2.0
    assert spec.rain is None and spec.snow is None and spec.noise is None
    assert parse_spec(" rain : rate = 12 , extinction = goodin ").rain.extinction == "goodin"
    assert parse_spec("vegetation:lad_m2_m3=1,density_per_100m=4").vegetation.density_per_100m == 4
    assert parse_spec("fog").fog == FogParams()


def test_clear_is_the_default_and_has_no_effects():
    for text in ("clear", "", "  clear "):
        spec = parse_spec(text)
        assert spec == WeatherSpec() and spec.is_clear and str(spec) == "clear"
    assert parse_spec(ZERO).is_clear


def test_text_round_trip():
    for text in ("fog:visibility_m=50+vegetation:lad_m2_m3=2.5", "storm", "fog-bushes", ZERO):
        spec = parse_spec(text)
        assert parse_spec(str(spec)) == spec


def test_presets_have_physical_values():
    assert [parse_spec(f"fog-{v}m").fog.visibility_m for v in (300, 100, 50, 25)] == [
        300,
        100,
        50,
        25,
    ]
    assert [parse_spec(f"rain-{r}mmh").rain.rate_mm_h for r in ("2.5", "10", "25", "50")] == [
        2.5,
        10,
        25,
        50,
    ]
    assert [parse_spec(f"snow-{r}mmh").snow.rate_mm_h for r in ("0.5", "1.5", "2.5")] == [
        0.5,
        1.5,
        2.5,
    ]
    sparse, dense = parse_spec("vegetation-sparse").vegetation, parse_spec("vegetation-dense")
    assert sparse.density_per_100m < dense.vegetation.density_per_100m
    assert sparse.lad_m2_m3 < dense.vegetation.lad_m2_m3
    for name in PRESETS:
        assert not parse_spec(name).is_clear, name


def test_single_model_presets_take_overrides():
    spec = parse_spec("fog-50m:fluctuation_sigma=0+rain-10mmh:spray_visibility_m=20")
    assert spec.fog.visibility_m == 50 and spec.fog.fluctuation_sigma == 0
    assert spec.rain.rate_mm_h == 10 and spec.rain.spray_visibility_m == 20


def test_effects_run_in_physical_order_whatever_the_text_order():
    assert parse_spec("noise+rain+fog") == parse_spec("fog+rain+noise")
    assert [n for n, _ in parse_spec("noise+snow+fog+vegetation").effects()] == [
        "vegetation",
        "fog",
        "snow",
        "noise",
    ]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            "fgo:visibility_m=50",
            [
                "unknown weather model or preset 'fgo'",
                "fog",
                "rain",
                "snow",
                "vegetation",
                "noise",
                "fog-50m",
                "storm",
            ],
        ),
        (
            "fog:visiblity_m=50",
            ["fog has no parameter 'visiblity_m'", "visibility_m", "backscatter_gain"],
        ),
        ("fog:visibility_m=0", ["fog.visibility_m", "(0, inf] m"]),
        ("fog:visibility_m=-10", ["fog.visibility_m"]),
        ("fog:visibility_m=nan", ["fog.visibility_m", "NaN"]),
        ("rain:rate_mm_h=-2", ["rain.rate_mm_h", "[0, 300] mm/h"]),
        ("snow:rate_mm_h=-1", ["snow.rate_mm_h"]),
        ("vegetation:lad=nan", ["vegetation.lad_m2_m3", "NaN"]),
        ("fog:visibility_m=fifty", ["fog.visibility_m needs a number"]),
        ("fog:visibility_m", ["expected name=value"]),
        ("fog:visibility_m=50,visibility=60", ["set twice"]),
        ("fog+fog-50m", ["fog appears more than once"]),
        ("fog++rain", ["empty term"]),
        ("clear+fog", ["'clear' cannot be combined"]),
        ("storm:rate_mm_h=5", ["combines several models"]),
        ("noise:dead_beam=1.5", ["noise.dead_beam needs a number"]),
    ],
)
def test_bad_specs_are_clear_errors(text, words):
    with pytest.raises(InputError) as err:
        parse_spec(text)
    for word in words:
        assert word in str(err.value), str(err.value)


def test_describe_models_lists_every_parameter_with_unit_default_and_range():
    text = describe_models()
    for name, model in MODELS.items():
        assert f"{name}: " in text
        for field_name in model.params.__dataclass_fields__:
            assert field_name in text
    for name in PRESETS:
        assert name in text
    assert "visibility_m (visibility, mor_m)  m     100" in text
    assert "(0, inf] m" in text and "[0, 300] mm/h" in text and "m^2/m^3" in text


def test_zero_severity_is_the_identity_bit_for_bit(highway, highway_context):
    for text in ("clear", ZERO):
        result = apply_weather(highway.image, text, np.random.SeedSequence(0), highway_context)
        assert_same_returns(result.image, highway.image)
        assert result.before == result.after == highway.image.source_counts()
        for report in result.reports:
            assert report.totals()["moved"] == report.totals()["dropped"] == 0


def test_same_seed_same_weather(highway, highway_context):
    runs = [
        apply_weather(highway.image, "storm", np.random.SeedSequence(3), highway_context)
        for _ in range(2)
    ]
    assert_same_returns(runs[0].image, runs[1].image)
    other = apply_weather(highway.image, "storm", np.random.SeedSequence(4), highway_context)
    assert not np.array_equal(other.image.range_m, runs[0].image.range_m)
    # A Generator is advanced: successive sweeps get fresh weather, reproducibly.
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    first = apply_weather(highway.image, "rain-10mmh", rng_a, highway_context)
    second = apply_weather(highway.image, "rain-10mmh", rng_a, highway_context)
    again = apply_weather(highway.image, "rain-10mmh", rng_b, highway_context)
    assert_same_returns(first.image, again.image)
    assert not np.array_equal(first.image.range_m, second.image.range_m)


def test_every_ray_is_accounted_for_and_every_return_has_a_source(highway, highway_context):
    image = highway.image
    text = "fog-50m+rain:rate_mm_h=25,spray_visibility_m=20+snow-0.5mmh+vegetation-dense"
    result = apply_weather(
        image, text + "+sensor-faults", np.random.SeedSequence(6), highway_context
    )
    out = result.image
    n = image.range_m.size
    counts = result.before
    for report in result.reports:
        totals = report.totals()
        assert sum(totals.values()) == report.n_rays == n
        # The report chains: its "before" is the previous "after".
        before = {
            SOURCE_NAMES[k]: int(c) for k, c in enumerate(report.transitions.sum(axis=1)) if c
        }
        assert before == counts
        counts = {SOURCE_NAMES[k]: int(c) for k, c in enumerate(report.after_counts) if c}
    assert counts == result.after == out.source_counts()
    assert {r.effect for r in result.reports} == {"vegetation", "fog", "rain", "snow", "noise"}
    new_sources = set().union(*(r.new for r in result.reports))
    assert new_sources <= {"FOG", "RAIN", "SNOW", "VEGETATION", "NOISE"}
    assert {"FOG", "RAIN", "SNOW", "VEGETATION"} <= set(result.after)
    hit = out.source != Source.NONE
    assert np.all(np.isfinite(out.range_m[hit])) and np.all(np.isinf(out.range_m[~hit]))
    assert np.all(out.intensity[~hit] == 0) and np.all(out.object_id[~hit] == -1)
    clutter = np.isin(
        out.source, (Source.FOG, Source.RAIN, Source.SNOW, Source.VEGETATION, Source.NOISE)
    )
    assert np.all(out.object_id[clutter] == -1)
    assert result.to_dict()["effects"][0]["effect"] == "vegetation"


def test_inputs_are_untouched(highway, highway_context):
    before = {k: getattr(highway.image, k).copy() for k in ("range_m", "intensity", "source")}
    apply_weather(highway.image, "storm", np.random.SeedSequence(7), highway_context)
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(highway.image, k), v)


def test_effects_draw_from_independent_streams(highway, highway_context):
    """Changing or adding one effect leaves the others' random numbers unchanged.

    Rays that carry the same return when the noise effect starts get the same
    range jitter and dropout, whatever fog or snow did before.
    """
    image = highway.image
    seed = np.random.SeedSequence(8)
    faults = "noise:range_sigma_m=0.05,dropout_fraction=0.3"

    def run(text):
        return apply_weather(image, text, seed, highway_context).image

    reference, reference_input = run(f"fog-100m+{faults}"), run("fog-100m")
    for before in ("fog-25m", "fog-100m+snow-2.5mmh", "clear"):
        other, other_input = run(f"{before}+{faults}" if before != "clear" else faults), run(before)
        same = (other_input.range_m == reference_input.range_m) & (
            other_input.source == Source.GROUND
        )
        assert same.sum() > 10_000
        np.testing.assert_array_equal(other.range_m[same], reference.range_m[same])

    # Streams are keyed by name, not position: an effect's draws do not depend on which
    # effects were seeded before it (SeedSequence.spawn would count them), and differ by name.
    def draws(seed):
        return np.random.default_rng(seed).random(4)

    first = draws(effect_seed(np.random.SeedSequence(9), "rain"))
    root = np.random.SeedSequence(9)
    effect_seed(root, "fog"), effect_seed(root, "snow")
    np.testing.assert_array_equal(draws(effect_seed(root, "rain")), first)
    assert not np.array_equal(draws(effect_seed(root, "fog")), first)


def test_within_an_effect_the_drops_do_not_depend_on_spray(highway, highway_context):
    seed = np.random.SeedSequence(10)
    plain = apply_weather(highway.image, "rain-25mmh", seed, highway_context).image
    spray = apply_weather(
        highway.image, "rain-25mmh:spray_visibility_m=20", seed, highway_context
    ).image
    untouched = spray.source != Source.RAIN
    untouched &= plain.source != Source.RAIN
    np.testing.assert_array_equal(plain.range_m[untouched], spray.range_m[untouched])


def test_bad_arguments_are_clear_errors(highway, highway_context):
    with pytest.raises(InputError, match="Generator or SeedSequence"):
        apply_weather(highway.image, "fog", 42, highway_context)
    with pytest.raises(InputError, match="RangeImage"):
        apply_weather(highway.image.range_m, "fog", np.random.SeedSequence(0), highway_context)
    with pytest.raises(InputError, match="WeatherContext"):
        apply_weather(highway.image, "fog", np.random.SeedSequence(0), None)
    with pytest.raises(InputError, match="vehicles"):
        apply_weather(
            highway.image, "rain:spray_visibility_m=10", np.random.SeedSequence(0), WeatherContext()
        )
    assert math.isinf(parse_spec("fog:visibility_m=inf").fog.visibility_m)
