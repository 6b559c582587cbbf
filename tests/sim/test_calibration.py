"""The sensor calibration: threshold, detection probability, intensity response, bad input."""

import math

import numpy as np
import pytest
from scipy import optimize, stats

from sim.lidar import KITTI_HDL64E, hdl32e, hdl64e, vlp32c
from sim.lidar_data import SOURCE_NAMES, InputError, RangeImage, SensorCalibration, Source


def test_threshold_and_margins():
    cal = SensorCalibration(reference_reflectivity=0.1, reference_range_m=40.0)
    assert cal.threshold_power_m2 == pytest.approx(0.1 / 1600)
    # a 10 % Lambertian target at normal incidence at the reference range: margin 1
    assert float(cal.margin(np.float32(0.1 / 40.0**2))) == pytest.approx(1.0)
    # a four times brighter one at twice the range: the same margin
    assert float(cal.margin(np.float32(0.4 / 80.0**2))) == pytest.approx(1.0)


def test_detection_probability_and_realised_margins():
    cal = SensorCalibration(detection_sigma=1.5)
    q = np.array([0.1, 1.0, 4.0])
    np.testing.assert_allclose(cal.detection_probability(q), stats.norm.cdf(np.log(q) / 1.5))
    z = np.random.default_rng(0).standard_normal(400_000).astype(np.float32)
    for margin in q:
        realised = cal.realised_margin(np.float32(margin), z)
        assert np.mean(realised >= 1.0) == pytest.approx(
            stats.norm.cdf(np.log(margin) / 1.5), abs=0.003
        )
        assert np.std(np.log(realised)) == pytest.approx(1.5, rel=0.01)
    sharp = SensorCalibration(detection_sigma=0.0)
    np.testing.assert_array_equal(sharp.detection_probability([0.99, 1.0, 1.01]), [0, 1, 1])


@pytest.mark.parametrize("alpha", [0.0, 0.001, 0.03, 0.2])
def test_range_at_margin_solves_the_attenuated_lidar_equation(alpha):
    cal = SensorCalibration(reference_range_m=37.5)
    r = float(cal.range_at_margin(0.5, alpha, margin=2.0))

    def margin(x):
        return 0.5 / 0.1 * (37.5 / x) ** 2 * math.exp(-2 * alpha * x) - 2.0

    assert r == pytest.approx(optimize.brentq(margin, 0.1, 1000.0), rel=1e-9)


def test_intensity_response_floor_saturation_and_attenuation():
    cal = SensorCalibration(
        intensity_scale=0.65,
        intensity_exponent=0.5,
        normalisation_range_m=20.0,
        intensity_floor=0.14,
        intensity_step=0.0,
    )
    r = np.array([5.0, 20.0, 40.0, 80.0], np.float32)
    rho = np.float32(0.5)
    got = cal.intensity(rho / (r * r), r)
    # range-compensated to 20 m, then falling as (20 / R)^(2 * 0.5) = 20 / R
    expected = 0.65 * np.sqrt(0.5) * np.minimum(1.0, 20.0 / r)
    expected[expected < 0.14] = 0.0
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert got[-1] == 0.0  # 0.115 at 80 m reads 0
    assert float(cal.intensity(np.float32(50.0), np.float32(1.0))) == 1.0  # saturates
    # halving the power scales the intensity by 0.5^exponent, and floors again
    np.testing.assert_allclose(
        cal.attenuated_intensity(got[:2], 0.5), got[:2] * 0.5**0.5, rtol=1e-6
    )
    assert cal.attenuated_intensity(got[2:3], 0.25)[0] == 0.0
    calibrated = SensorCalibration()  # calibrated reflectivity: I = reflectivity x cos
    np.testing.assert_allclose(calibrated.intensity(rho / (r * r), r), 0.5, rtol=1e-6)
    # in whole percent: 0.004 reads 0, 0.006 reads 0.01
    np.testing.assert_allclose(
        calibrated.intensity(np.float32([0.004, 0.006, 0.123]), 1.0), [0, 0.01, 0.12]
    )


def test_compiled_report_is_numpys(monkeypatch):
    """The reported intensity in one compiled pass: numpy's float32s, NaN and -0 included."""
    pytest.importorskip("numba")
    from sim import compiled

    rng = np.random.default_rng(9)
    step = 0.01
    values = [
        rng.uniform(0.0, 1.3, (40, 50)).astype(np.float32),  # 2-D, saturating
        np.float32([-0.0, 0.0, 0.005, 0.015, 0.025, 0.14, 0.1399, np.nan, 1.0, 1.0000001]),
        (np.arange(200) * step + step / 2).astype(np.float32),  # ties between steps
        rng.uniform(0.0, 1.3, 300),  # float64 in
        np.zeros(0, np.float32),
    ]
    cals = [
        SensorCalibration(intensity_floor=0.14, intensity_step=step),
        SensorCalibration(intensity_floor=0.0, intensity_step=step),
        SensorCalibration(intensity_floor=0.14, intensity_step=0.0),
    ]
    fast = [cal.report(v) for cal in cals for v in values]
    monkeypatch.setattr(compiled, "numba", None)
    slow = [cal.report(v) for cal in cals for v in values]
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype == np.float32 and a.shape == b.shape
        np.testing.assert_array_equal(np.signbit(a), np.signbit(b))


def test_presets_share_one_detection_curve_scaled_to_their_rated_range():
    for sensor, rated in ((hdl32e(), 100.0), (vlp32c(), 200.0), (hdl64e(), 120.0)):
        cal = sensor.calibration
        assert cal.max_range_m == rated == sensor.max_range_m
        assert cal.reference_range_m == pytest.approx(0.375 * rated)
        assert cal.detection_sigma == KITTI_HDL64E.detection_sigma
    # KITTI's HDL-64E datasheet: pavement (0.2, the scene's asphalt) to 50 m, cars to 120 m
    asphalt_50m = KITTI_HDL64E.detection_probability(KITTI_HDL64E.margin(0.2 / 50.0**2))
    assert 0.5 < asphalt_50m < 0.7


def test_range_images_check_margins_and_hard_ranges():
    shape = (2, 3)
    r = np.full(shape, np.inf, np.float32)
    r[0, 0] = 10.0
    source = np.zeros(shape, np.uint8)
    source[0, 0] = Source.VEHICLE
    args = (r, np.full(shape, 0.0), source, np.full(shape, -1), [0.0, 1.0], np.zeros(shape))
    image = RangeImage(*args)
    # defaults: the margin the intensity implies (at least 1); hard surfaces end their rays
    assert image.margin[0, 0] >= 1.0 and image.margin[1, 1] == 0
    assert image.hard_range_m[0, 0] == 10.0 and np.isinf(image.hard_range_m[1, 1])
    assert image.open_end_m[1, 1] == image.calibration.max_range_m
    with pytest.raises(InputError, match="margin >= 1"):
        RangeImage(*args, margin=np.full(shape, 0.5))
    with pytest.raises(InputError, match="finite exactly where"):
        RangeImage(np.full(shape, 5.0), *args[1:])
    for bad in (-1.0, np.nan):
        with pytest.raises(InputError, match="hard_range_m"):
            RangeImage(*args, hard_range_m=np.full(shape, bad))
    for bad in (0.0, -3.0, np.nan):
        r_bad = r.copy()
        r_bad[0, 0] = bad
        with pytest.raises(InputError, match="range_m: must be > 0 or inf"):
            RangeImage(r_bad, *args[1:])


def _error(make):
    try:
        make()
    except InputError as exc:
        return str(exc)
    return None


def test_compiled_range_image_checks_raise_the_numpy_checks_errors(monkeypatch):
    """Every per-pixel check, one bad pixel at a time: the same error both ways."""
    pytest.importorskip("numba")
    from sim import compiled

    shape = (3, 4)
    good = {
        "range_m": np.where(np.eye(3, 4, dtype=bool), 12.0, np.inf).astype(np.float32),
        "intensity": np.where(np.eye(3, 4, dtype=bool), 0.4, 0.0).astype(np.float32),
        "source": np.where(np.eye(3, 4, dtype=bool), int(Source.VEHICLE), 0).astype(np.uint8),
        "object_id": np.full(shape, -1),
        "elevation_deg": [-1.0, 0.0, 1.0],
        "azimuth_deg": np.zeros(shape),
        "margin": np.where(np.eye(3, 4, dtype=bool), 2.0, 0.0).astype(np.float32),
        "hard_range_m": np.where(np.eye(3, 4, dtype=bool), 12.0, np.inf).astype(np.float32),
    }
    good["hard_range_m"][2, 3] = 0.0  # the carrying vehicle's own body: no return
    good["margin"][1, 1] = 1.0  # just detected
    good["source"][2, 2], good["range_m"][2, 2] = max(SOURCE_NAMES), 30.0  # the last code
    good["margin"][2, 2] = good["intensity"][2, 2] = 1.0
    first, empty = (0, 0), (0, 1)  # a return, a ray without one
    bad_pixels = [
        ("range_m", first, -2.0), ("range_m", first, np.nan), ("intensity", first, np.nan),
        ("intensity", first, 1.5), ("intensity", first, -0.1),
        ("source", empty, max(SOURCE_NAMES) + 1), ("azimuth_deg", first, np.inf),
        ("range_m", first, np.inf), ("range_m", empty, 8.0), ("margin", first, np.nan),
        ("margin", first, 0.99), ("hard_range_m", first, -1.0), ("hard_range_m", first, np.nan),
    ]  # fmt: skip
    cases = [good] + [{**good, name: good[name].copy()} for name, _, _ in bad_pixels]
    for case, (name, pixel, value) in zip(cases[1:], bad_pixels, strict=True):
        case[name][pixel] = value
    fast = [_error(lambda c=case: RangeImage(**c)) for case in cases]
    monkeypatch.setattr(compiled, "numba", None)
    slow = [_error(lambda c=case: RangeImage(**c)) for case in cases]
    assert fast == slow
    assert fast[0] is None and all(fast[1:])
    assert len(set(fast[1:])) == 9  # each check named on its own


def test_bad_calibration():
    with pytest.raises(InputError, match=r"sensor.max_range_m: 0 is outside \(0, 10000\]"):
        SensorCalibration(max_range_m=0.0)
    with pytest.raises(InputError, match="sensor.min_range_m"):
        SensorCalibration(min_range_m=50.0, max_range_m=20.0)
    with pytest.raises(InputError, match="sensor.detection_sigma: expected a number"):
        SensorCalibration(detection_sigma=float("nan"))
    with pytest.raises(InputError, match="sensor.intensity_floor"):
        SensorCalibration(intensity_floor=1.5)
