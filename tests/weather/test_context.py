"""Sensor calibration (threshold, margins, detection fluctuation) and fast draws."""

import math

import numpy as np
import pytest
from scipy import optimize, stats

from sim.scan import InputError
from weather import draws
from weather.context import SensorCalibration, WeatherContext


def test_threshold_calibration():
    sensor = SensorCalibration(max_range_m=100.0, calibration_reflectivity=0.1)
    assert sensor.threshold_power_m2 == pytest.approx(1e-5)
    # The calibration target is just detectable at the calibration range.
    assert float(sensor.margin(np.float32(0.1), np.float32(100.0))) == pytest.approx(1.0)
    assert float(sensor.clear_margin(np.float32(0.01), np.float32(80.0))) == 1.0
    # Returns are reported range-compensated: intensity = power * R^2.
    assert float(sensor.intensity_of(np.float32(1e-5), np.float32(100.0))) == pytest.approx(0.1)


@pytest.mark.parametrize("alpha", [0.0, 0.001, 0.03, 0.2])
def test_range_at_margin_solves_the_attenuated_lidar_equation(alpha):
    sensor = SensorCalibration()
    r = float(sensor.range_at_margin(0.5, alpha, margin=2.0))

    def margin(x):
        return 0.5 / 0.1 * (100.0 / x) ** 2 * math.exp(-2 * alpha * x) - 2.0

    assert r == pytest.approx(optimize.brentq(margin, 0.1, 1000.0), rel=1e-9)


def test_detection_survival():
    u = draws.uniform(np.random.default_rng(0), 200_000)
    q0 = np.full(len(u), 3.0, dtype=np.float32)
    sharp = SensorCalibration(detection_sigma=0.0)
    assert sharp.survives(q0, np.full(len(u), 0.34, np.float32), u).all()
    assert not sharp.survives(q0, np.full(len(u), 0.33, np.float32), u).any()
    soft = SensorCalibration(detection_sigma=0.3)
    assert soft.survives(q0, np.ones(len(u), np.float32), u).all()  # no loss, no change
    # D(q) = 1 / (1 + q^-k), k = pi / (sqrt(3) sigma): P = D(q0 L) / D(q0).
    k = math.pi / (math.sqrt(3) * 0.3)
    for loss in (0.2, 0.33, 0.5):
        expected = (1 + 3.0**-k) / (1 + (3.0 * loss) ** -k)
        kept = soft.survives(q0, np.full(len(u), loss, np.float32), u).mean()
        assert kept == pytest.approx(expected, abs=0.005)


def test_bad_calibration_and_context():
    with pytest.raises(InputError, match=r"sensor.max_range_m.*\(0, 10000\] m"):
        SensorCalibration(max_range_m=0.0)
    with pytest.raises(InputError, match="sensor.min_range_m"):
        SensorCalibration(min_range_m=50.0, max_range_m=20.0)
    with pytest.raises(InputError, match="rigid"):
        WeatherContext(world_to_sensor=2 * np.eye(4))
    with pytest.raises(InputError, match="SensorCalibration"):
        WeatherContext(sensor="hdl32e")


def test_fast_draws_have_the_right_distributions():
    rng = np.random.default_rng(1)
    n = 100_000
    for sample, reference in (
        (draws.normal(rng, n), stats.norm()),
        (draws.exponential(rng, n), stats.expon()),
        (draws.beta_2(rng, 20.0, n), stats.beta(2, 20)),
    ):
        assert sample.dtype == np.float32 and len(sample) == n
        assert stats.kstest(sample, reference.cdf).pvalue > 1e-3
    kept = draws.bernoulli_subset(rng, 50_000, 0.02)
    assert len(np.unique(kept)) == len(kept) and np.all(np.diff(kept) > 0)
    assert len(kept) == pytest.approx(1000, abs=4 * math.sqrt(1000))
