"""The numba kernels against their numpy twins, on realistic sweeps with fixed seeds.

Each case runs the same weather twice from the same seed, once with the
kernels and once with ``sim.compiled.numba`` set to None (the numpy
twins, as without numba): the two must give the same sweep and the same
bookkeeping.
"""

import math

import numpy as np
import pytest

from sim import compiled
from sim.lidar_data import RangeImage, Source
from weather import WeatherContext, apply_weather, parse_spec, place_volumes, porous
from weather.returns import EffectReport
from weather.synthetic import hdl32e_geometry, scene_image, wall_image

pytest.importorskip("numba")

SPECS = [
    "storm",
    "fog-bushes",
    "vegetation-sparse",
    "rain-2.5mmh",
    "rain:rate_mm_h=10,extinction=goodin",
    "snow-2.5mmh",
    "snow:rate_mm_h=1.5,flake_reflectivity=0.9",
    "sensor-faults",
    "fog-25m+rain:rate_mm_h=50,spray_visibility_m=15+snow-2.5mmh+vegetation-dense+sensor-faults",
]


def _both(image, spec, seed, context, monkeypatch):
    """apply_weather with the kernels, then with the numpy twins."""
    fast = apply_weather(image, spec, np.random.SeedSequence(seed), context)
    with monkeypatch.context() as patch:
        patch.setattr(compiled, "numba", None)
        reference = apply_weather(image, spec, np.random.SeedSequence(seed), context)
    return fast, reference


def assert_twins_agree(fast, reference):
    """Same returns (intensities to float32 precision) and the same bookkeeping."""
    a, b = fast.image, reference.image
    np.testing.assert_array_equal(a.source, b.source)
    np.testing.assert_array_equal(a.object_id, b.object_id)
    np.testing.assert_array_equal(a.range_m, b.range_m)
    np.testing.assert_allclose(a.intensity, b.intensity, rtol=1e-6, atol=0)
    np.testing.assert_allclose(a.margin, b.margin, rtol=1e-6, atol=0)
    for ra, rb in zip(fast.reports, reference.reports, strict=True):
        np.testing.assert_array_equal(ra.transitions, rb.transitions)


def _context(highway, spec, world_to_sensor=None):
    params = parse_spec(spec).vegetation or parse_spec("vegetation-dense").vegetation
    return WeatherContext(
        world_to_sensor=highway.world_to_sensor if world_to_sensor is None else world_to_sensor,
        vegetation=place_volumes(highway.road, params, np.random.default_rng(0)),
        vehicles=highway.vehicles,
    )


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("seed", [0, 1])
def test_kernels_match_the_numpy_twins_on_the_highway(highway, spec, seed, monkeypatch):
    fast, reference = _both(highway.image, spec, seed, _context(highway, spec), monkeypatch)
    assert_twins_agree(fast, reference)
    changed = sum(
        r.totals()["moved"] + r.totals()["dropped"] + r.totals()["new"] for r in fast.reports
    )
    assert changed > 100  # the weather did something to compare


def test_kernels_match_with_a_pitched_sensor(highway, monkeypatch):
    """Volumes tilted in the sensor frame."""
    pitch = math.radians(4.0)
    rotation = np.array(
        [[math.cos(pitch), 0, -math.sin(pitch)], [0, 1, 0], [math.sin(pitch), 0, math.cos(pitch)]]
    )
    world_to_sensor = np.eye(4)
    world_to_sensor[:3, :3] = rotation
    world_to_sensor[:3, 3] = rotation @ highway.world_to_sensor[:3, 3]
    context = _context(highway, "storm", world_to_sensor)
    for spec in ("storm", "snow-1.5mmh"):
        fast, reference = _both(highway.image, spec, 2, context, monkeypatch)
        assert_twins_agree(fast, reference)


def test_kernels_match_on_an_irregular_azimuth_grid_a_wall_and_the_sky(highway, monkeypatch):
    el, az = hdl32e_geometry(720)
    shuffled = az[:, np.random.default_rng(3).permutation(720)]
    images = [scene_image(el, shuffled), wall_image(30.0)]
    images.append(RangeImage(*(np.full(az.shape, v) for v in (np.inf, 0, 0, -1)), el, az))
    context = _context(highway, "storm")
    for image in images:
        fast, reference = _both(image, "storm+snow-0.5mmh", 4, context, monkeypatch)
        assert_twins_agree(fast, reference)


def test_first_hits_twins_agree_on_overlapping_volumes(monkeypatch):
    """Several volumes on the same rays, boxes and ellipsoids: the nearest hit wins."""
    el, az = hdl32e_geometry(1000)
    image = scene_image(el, az)
    volumes = porous.Volumes(
        np.array([[6.0, 3.0, -1.2], [6.5, 3.2, -1.0], [7.0, 2.5, -0.8], [-5.0, -4.0, -1.0]]),
        np.array([[2.0, 1.0, 0.8], [1.0, 1.5, 1.0], [3.0, 0.5, 0.6], [2.0, 2.0, 2.0]]),
        np.array([0.4, -0.2, 1.0, 2.5]),
        np.array([False, True, True, False]),
    )
    stop = np.minimum(image.range_m, np.float32(100.0))
    extinction = np.array([0.5, 2.0, 1.0, 0.7])

    def hits():
        return porous.first_hits(
            image, volumes, np.eye(4), extinction, stop, np.random.default_rng(5)
        )

    fast = hits()
    monkeypatch.setattr(compiled, "numba", None)
    reference = hits()
    assert len(fast.ray) > 500 and len(set(fast.volume.tolist())) == 4
    for name in ("ray", "depth_m", "volume"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name))


def test_transition_counts_twins_agree(monkeypatch):
    rng = np.random.default_rng(6)
    before = rng.integers(0, 9, (32, 2170)).astype(np.uint8)
    after = np.where(rng.random(before.shape) < 0.2, rng.integers(0, 9, before.shape), before)
    after = after.astype(np.uint8)
    fast = EffectReport.between("x", before, after)
    monkeypatch.setattr(compiled, "numba", None)
    reference = EffectReport.between("x", before, after)
    np.testing.assert_array_equal(fast.transitions, reference.transitions)
    assert fast.n_rays == before.size
    assert fast.transitions[Source.NONE, Source.NONE] == np.sum((before == 0) & (after == 0))


def test_ray_geometry_is_cached_per_sensor_and_checks_the_elevations():
    el, az = hdl32e_geometry(360)
    image = scene_image(el, az)
    tilted = scene_image(el + 1.0, image.azimuth_deg)  # the same azimuth array
    assert tilted.azimuth_deg is image.azimuth_deg
    first = porous._RayGeometry.of(image)
    assert porous._RayGeometry.of(image) is first
    other = porous._RayGeometry.of(tilted)
    expected = tilted.directions().reshape(-1, 3).T
    np.testing.assert_allclose(other.direction, expected, atol=1e-6)
    assert not np.allclose(other.direction, first.direction)
