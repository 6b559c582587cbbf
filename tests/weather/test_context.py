"""The weather context and the fast draws (calibration: tests/sim/test_calibration.py)."""

import math

import numpy as np
import pytest
from scipy import stats

from sim.lidar_data import InputError
from weather import draws
from weather.context import WeatherContext


def test_bad_context():
    with pytest.raises(InputError, match="rigid"):
        WeatherContext(world_to_sensor=2 * np.eye(4))
    with pytest.raises(InputError, match="Volumes"):
        WeatherContext(vegetation="bushes")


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
