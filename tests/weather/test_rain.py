"""Rain: Marshall-Palmer / Goodin oracles, LISA's scatter statistics, noise, spray."""

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.lidar_data import InputError, SensorCalibration, Source
from tests.weather.conftest import assert_same_returns
from weather import particles
from weather.context import WeatherContext
from weather.rain import (
    RainParams,
    goodin_extinction_per_m,
    marshall_palmer_extinction_per_m,
    marshall_palmer_number_density_m3,
    population,
    rain,
    spray_volumes,
)
from weather.snow import SnowParams
from weather.snow import population as snow_population
from weather.synthetic import wall_image

CONTEXT = WeatherContext()
# LISA's calibration: P_min = 0.9 / R_max^2 with R_max = 200 m.
LISA = SensorCalibration(
    max_range_m=200.0, reference_reflectivity=0.9, reference_range_m=200.0, detection_sigma=0.0
)


@pytest.mark.parametrize(("rate", "density"), [(2.5, 1997), (10, 2789), (50, 4055)])
def test_marshall_palmer_number_density(rate, density):
    assert marshall_palmer_number_density_m3(rate) == pytest.approx(density, abs=1.0)


@pytest.mark.parametrize(("rate", "alpha"), [(2.5, 6.5e-4), (10, 1.6e-3), (50, 4.3e-3)])
def test_marshall_palmer_extinction(rate, alpha):
    value = marshall_palmer_extinction_per_m(rate)
    assert value == pytest.approx(alpha, rel=0.03)
    assert value == pytest.approx(3.65e-4 * rate**0.63, rel=0.10)
    # Ulbrich & Atlas, 1.45 R^0.64 dB/km (as compared in LISA's tests).
    assert value == pytest.approx(1.45 * rate**0.64 / (10 * math.log10(math.e)) / 1e3, rel=0.15)


@pytest.mark.parametrize(("rate", "alpha"), [(2.5, 0.0173), (10, 0.0398), (50, 0.105)])
def test_goodin_extinction(rate, alpha):
    assert goodin_extinction_per_m(rate) == pytest.approx(alpha, abs=5e-4)
    assert RainParams(rate_mm_h=rate, extinction="goodin").extinction_per_m == pytest.approx(
        alpha, abs=5e-4
    )


# weather-physics.md section 2.2: a re-implementation of LISA's Monte Carlo
# (2000 trials each), target range R0 and reflectivity rho; +-50 % relative or
# three standard errors of those 2000 trials, whichever is larger.
LISA_ORACLE = [
    (2.5, 100, 0.5, 0.008),
    (10, 60, 0.2, 0.026),
    (10, 100, 0.5, 0.037),
    (50, 60, 0.2, 0.10),
    (50, 100, 0.5, 0.14),
]


@pytest.mark.parametrize(("rate", "r0", "rho", "expected"), LISA_ORACLE)
def test_scatter_probability_matches_lisa_monte_carlo(rate, r0, rho, expected):
    pop = population(RainParams(rate_mm_h=rate))
    power = rho * math.exp(-2 * pop.extinction_per_m * r0) / r0**2
    p = float(particles.scatter_probability(pop, LISA, 1.5, power, r0))
    tolerance = max(0.5 * expected, 3 * math.sqrt(expected * (1 - expected) / 2000))
    assert abs(p - expected) <= tolerance


def test_distant_target_in_very_heavy_rain_is_lost_or_scattered():
    """LISA oracle: 50 mm/h, R0 = 100 m, rho = 0.5 is lost 86 % of the time, else scattered."""
    pop = population(RainParams(rate_mm_h=50))
    assert 0.5 * math.exp(-2 * pop.extinction_per_m * 100) / 100**2 < LISA.threshold_power_m2
    # Clear air: R_det = R_max sqrt(rho / 0.9): 66.7 m for rho = 0.1.
    assert float(LISA.range_at_margin(0.1, 0.0)) == pytest.approx(66.7, abs=0.1)
    assert float(LISA.range_at_margin(0.1, pop.extinction_per_m)) < 66.7


def _brute_force_probability(pop, sensor, power, r0, n_trials, rng, reach_m=30.0):
    """LISA's algorithm with Poisson counts: P(a drop in front of r0 outshines the target)."""
    theta = sensor.beam_divergence_rad
    reach = min(reach_m, r0)
    volume = math.pi / 12 * theta**2 * reach**3  # the cone up to reach
    counts = rng.poisson(pop.number_density_m3 * volume, n_trials)
    r = reach * rng.random(counts.sum()) ** (1 / 3)
    d = pop.min_diameter_mm + rng.exponential(1 / pop.slope_per_mm, counts.sum())
    drop_power = particles.particle_power_m2(pop, theta, d, r)
    beats = (drop_power >= max(power, sensor.threshold_power_m2)) & (r > 1.5)
    trial = np.repeat(np.arange(n_trials), counts)
    return np.bincount(trial[beats], minlength=n_trials).astype(bool).mean()


def test_analytic_scatter_probability_matches_brute_force_drops():
    pop = population(RainParams(rate_mm_h=50))
    sensor = SensorCalibration()
    analytic = float(particles.scatter_probability(pop, sensor, 1.5, 0.0, np.inf))
    n = 20_000
    empirical = _brute_force_probability(pop, sensor, 0.0, np.inf, n, np.random.default_rng(0))
    sd = math.sqrt(analytic * (1 - analytic) / n)
    assert abs(empirical - analytic) < 4 * sd


@pytest.mark.slow
@pytest.mark.parametrize(
    ("make", "r0", "intensity"),
    [
        (lambda: population(RainParams(rate_mm_h=10)), 8.0, 0.05),
        (lambda: population(RainParams(rate_mm_h=50)), 20.0, 0.1),
        (lambda: snow_population(SnowParams(rate_mm_h=1.5)), 12.0, 0.3),
        (lambda: snow_population(SnowParams(rate_mm_h=2.5)), np.inf, 0.0),
    ],
)
def test_analytic_decision_matches_brute_force_particles_in_front_of_targets(make, r0, intensity):
    """200,000 brute-force trials per case; 4 standard errors."""
    pop = make()
    sensor = SensorCalibration()
    power = intensity * math.exp(-2 * pop.extinction_per_m * r0) / r0**2 if intensity else 0.0
    analytic = float(particles.scatter_probability(pop, sensor, 1.5, power, r0))
    n = 200_000
    empirical = _brute_force_probability(pop, sensor, power, r0, n, np.random.default_rng(1))
    assert abs(empirical - analytic) < 4 * math.sqrt(analytic * (1 - analytic) / n) + 1e-5


def test_zero_rate_is_the_identity():
    image = wall_image(40.0)
    out = rain(image, RainParams(rate_mm_h=0.0), np.random.default_rng(0), CONTEXT)
    assert_same_returns(out, image)


def test_rain_clutter_lies_close_to_the_sensor(sky):
    """Drop returns of sky rays: 99 % within 1.5 m (blind zone) to 7 m; median 1.8-2.5 m."""
    for rate in (2.5, 10.0, 50.0):
        out = rain(sky, RainParams(rate_mm_h=rate), np.random.default_rng(1), CONTEXT)
        r = out.range_m[out.source == Source.RAIN]
        assert len(r) > 200
        assert r.min() >= 1.5
        assert 1.8 <= np.median(r) <= 2.5
        assert np.quantile(r, 0.99) <= 7.0
        # Dim: a drop covers a small part of the beam and reflects 2 %.
        assert out.intensity[out.source == Source.RAIN].max() <= 0.02


def test_lost_or_converted_returns_grow_with_rain_rate(highway):
    image = highway.image
    solid = np.isin(image.source, (Source.GROUND, Source.VEHICLE))
    affected = []
    for rate in (0.5, 2.5, 10.0, 25.0, 50.0, 100.0):
        out = rain(image, RainParams(rate_mm_h=rate), np.random.default_rng(2), CONTEXT)
        affected.append(np.mean(out.source[solid] != image.source[solid]))
    assert np.all(np.diff(affected) > 0)


def test_range_noise_grows_with_rain_rate():
    """LISA's dR / sqrt(2 SNR) beyond the clear-air noise: mm at 30 m, growing with R."""
    image = wall_image(30.0)
    wall = image.source == Source.STRUCTURE
    outs = [
        rain(image, RainParams(rate_mm_h=rate), np.random.default_rng(2), CONTEXT)
        for rate in (2.5, 10.0, 25.0, 50.0, 100.0)
    ]
    kept = wall & np.logical_and.reduce([o.source == Source.STRUCTURE for o in outs])
    assert kept.sum() > 1000
    noise = [np.std(o.range_m[kept] - image.range_m[kept]) for o in outs]
    assert np.all(np.diff(noise) > 0)
    assert 1e-3 < noise[-1] < 1e-2


def test_goodin_model_adds_two_percent_range_noise():
    image = wall_image(15.0)
    out = rain(
        image, RainParams(rate_mm_h=10, extinction="goodin"), np.random.default_rng(3), CONTEXT
    )
    wall = (image.source == Source.STRUCTURE) & (out.source == Source.STRUCTURE)
    # Goodin: sigma = 0.02 R0 (1 - exp(-R))^2 = 0.3 m at 15 m, 10 mm/h.
    assert wall.sum() > 1000
    error = out.range_m[wall] - image.range_m[wall]
    assert np.std(error / image.range_m[wall]) == pytest.approx(0.02, rel=0.1)


def test_spray_appears_only_behind_moving_vehicles(highway):
    params = RainParams(rate_mm_h=0.0, spray_visibility_m=15.0)
    context = WeatherContext(world_to_sensor=highway.world_to_sensor, vehicles=highway.vehicles)
    out = rain(highway.image, params, np.random.default_rng(4), context)
    spray = out.source == Source.RAIN
    assert spray.sum() > 500
    points = out.to_points().xyz_m[out.to_points().source == Source.RAIN]
    world = points + highway.world_to_sensor[:3, 3] * -1  # sensor at (0, 0, 1.8)
    volumes, _ = spray_volumes(highway.vehicles, params)
    inside = np.zeros(len(world), dtype=bool)
    for c, h in zip(volumes.center_m, volumes.half_size_m, strict=True):
        inside |= np.all(np.abs(world - c) <= h + 1e-3, axis=1)
    assert inside.all()


def test_spray_needs_the_vehicles():
    with pytest.raises(InputError, match="vehicles"):
        rain(
            wall_image(20.0), RainParams(spray_visibility_m=20.0), np.random.default_rng(0), CONTEXT
        )


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"rate_mm_h": -1.0}, ["rain.rate_mm_h", "[0, 300] mm/h"]),
        ({"rate_mm_h": float("nan")}, ["rain.rate_mm_h", "NaN"]),
        ({"extinction": "mie"}, ["rain.extinction", "marshall_palmer, goodin"]),
        ({"spray_visibility_m": 0.0}, ["rain.spray_visibility_m"]),
    ],
)
def test_bad_rain_parameters_are_clear_errors(kwargs, words):
    with pytest.raises(InputError) as err:
        RainParams(**kwargs)
    for word in words:
        assert word in str(err.value)


def _ray_arrays(rng, n, p_min, reach):
    """Margins, ranges, hard ranges and two-way losses of a sweep, with the edge cases.

    No returns (margin 0, range inf), returns whose attenuated margin is
    exactly 1 (contest exactly P_min), open ends before, at and beyond the
    rated range and the return.
    """
    hit = rng.random(n) < 0.6
    range_m = np.where(hit, rng.uniform(1.0, 1.2 * reach, n), np.inf).astype(np.float32)
    two_way = np.where(hit, rng.uniform(0.2, 1.0, n), 0.0).astype(np.float32)
    margin = np.where(hit, rng.uniform(0.5, 50.0, n), 0.0).astype(np.float32)
    exact = hit & (rng.random(n) < 0.1)
    two_way[exact], margin[exact] = 1.0, 1.0
    hard = np.where(rng.random(n) < 0.5, range_m, rng.uniform(0.5, 1.5 * reach, n))
    hard[rng.random(n) < 0.2] = np.inf
    hard[rng.random(n) < 0.05] = reach
    return margin, range_m, hard.astype(np.float32), two_way


def test_compiled_contests_are_numpys(monkeypatch):
    """The rays' contests in one compiled pass: numpy's float32s, flags and indices exactly."""
    pytest.importorskip("numba")
    from sim import compiled

    p_min, reach = np.float32(LISA.threshold_power_m2), np.float32(LISA.max_range_m)
    rays = _ray_arrays(np.random.default_rng(6), 20000, p_min, reach)
    fast = particles._contests(*rays, p_min, reach)
    monkeypatch.setattr(compiled, "numba", None)
    slow = particles._contests(*rays, p_min, reach)
    for name, a, b in zip(fast._fields, fast, slow, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)
        assert a.dtype == b.dtype, name
    assert 0 < len(fast.above) < 20000 and 0 < fast.endless.sum() < 20000


def test_contest_rows_equal_the_tables_rows():
    """One logarithm for the rays that contest P_min itself, the same rows as for every ray."""
    table = particles.scatter_table(
        population(RainParams(rate_mm_h=25)), LISA.beam_divergence_rad, 1.5
    )
    p_min, reach = np.float32(LISA.threshold_power_m2), np.float32(LISA.max_range_m)
    contests = particles._contests(*_ray_arrays(np.random.default_rng(4), 5000, p_min, reach),
                                   p_min, reach)  # fmt: skip
    assert (contests.contest == p_min).mean() > 0.3
    rows = particles._contest_rows(table, contests, p_min)
    np.testing.assert_array_equal(rows, table._row(contests.contest))
    assert rows.dtype == np.float32


def test_compiled_bound_check_selects_the_rays_numpy_selects():
    """The one-pass kernel takes exactly the rays under the endless-ray bound, in order."""
    table = particles.scatter_table(
        population(RainParams(rate_mm_h=25)), LISA.beam_divergence_rad, 1.5
    )
    n_rows = len(table.log10_power)
    # a bound that differs in every row (the real one is 1 and 0 at the grid's ends)
    table = replace(table, endless_probability=np.linspace(0.9, 0.1, n_rows, dtype=np.float32))
    rng = np.random.default_rng(5)
    # rows below, inside and beyond the grid, and exactly on its integers and ends
    row = np.concatenate(
        [rng.uniform(-3.0, n_rows + 3.0, 20000), np.arange(-1, n_rows + 2)]
    ).astype(np.float32)
    bound = table._bound(row)
    # uniforms around each ray's bound, some exactly on it
    u = np.where(rng.random(len(row)) < 0.2, bound, bound * rng.uniform(0.5, 1.5, len(row)))
    u = u.astype(np.float32)
    expected = np.flatnonzero(u < table._bound(row))
    assert 0 < len(expected) < len(row)
    np.testing.assert_array_equal(
        particles._below_bound_kernel(u, row, table.endless_probability), expected
    )


def test_compiled_survivors_are_numpys(monkeypatch):
    """Lost and noisy returns in one compiled pass: numpy's indices and float32 sigmas."""
    pytest.importorskip("numba")
    from sim import compiled

    rng = np.random.default_rng(11)
    n = 20000
    source = np.where(rng.random(n) < 0.6, int(Source.GROUND), int(Source.NONE)).astype(np.uint8)
    q_clear = np.where(source > 0, rng.uniform(0.5, 60.0, n), 0.0).astype(np.float32)
    q_hard = (q_clear * rng.uniform(0.3, 1.0, n)).astype(np.float32)
    q_hard[:40], q_clear[40:80] = 1.0, q_hard[40:80]  # margins exactly 1; no loss at all
    range_m = np.where(source > 0, rng.uniform(1.0, 100.0, n), np.inf).astype(np.float32)
    range_m[80:120] = 1.0  # with 1 mm per metre and no SNR term: sigma exactly the floor
    win = np.sort(rng.choice(n, 3000, replace=False))
    rays = particles._Rays(
        rng.random(n, np.float32), range_m, range_m, source, q_clear, q_hard, q_hard, q_hard,
        np.zeros(n, bool),
    )  # fmt: skip
    noises = [
        particles.RangeNoise(per_metre=1e-3, snr_variance_m2=0.0),
        particles.RangeNoise(per_metre=0.0, snr_variance_m2=2e-4),
        particles.RangeNoise(per_metre=1e-4, snr_variance_m2=1e-6),
    ]
    fast = [particles._survivors(rays, win, noise) for noise in noises]
    monkeypatch.setattr(compiled, "numba", None)
    slow = [particles._survivors(rays, win, noise) for noise in noises]
    for f, s in zip(fast, slow, strict=True):
        for a, b in zip(f, s, strict=True):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
    assert all(0 < len(f[0]) and 0 < len(f[1]) < n for f in fast)
