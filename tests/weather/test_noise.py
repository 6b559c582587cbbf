"""Sensor faults: range noise, dropout, a dead beam, crosstalk."""

import numpy as np
import pytest

from sim.lidar_data import InputError, Source
from tests.weather.conftest import assert_same_returns
from weather.context import WeatherContext
from weather.noise import NoiseParams, noise
from weather.synthetic import wall_image

CONTEXT = WeatherContext()
OFF = {"range_sigma_m": 0.0, "dropout_fraction": 0.0, "dead_beam": -1, "crosstalk_fraction": 0.0}


def test_all_faults_off_is_the_identity():
    image = wall_image(20.0)
    assert_same_returns(noise(image, NoiseParams(**OFF), np.random.default_rng(0), CONTEXT), image)


def test_range_noise_has_the_requested_spread():
    image = wall_image(20.0)
    out = noise(
        image, NoiseParams(**{**OFF, "range_sigma_m": 0.05}), np.random.default_rng(1), CONTEXT
    )
    hit = image.source != Source.NONE
    error = out.range_m[hit] - image.range_m[hit]
    assert np.std(error) == pytest.approx(0.05, rel=0.02)
    assert abs(np.mean(error)) < 0.002
    np.testing.assert_array_equal(out.intensity, image.intensity)


def test_dropout_removes_the_requested_fraction():
    image = wall_image(20.0)
    out = noise(
        image, NoiseParams(**{**OFF, "dropout_fraction": 0.1}), np.random.default_rng(2), CONTEXT
    )
    hit = image.source != Source.NONE
    lost = np.mean(out.source[hit] == Source.NONE)
    assert lost == pytest.approx(0.1, abs=4 * np.sqrt(0.09 / hit.sum()))


def test_dead_beam_returns_nothing():
    image = wall_image(20.0)
    out = noise(image, NoiseParams(**{**OFF, "dead_beam": 5}), np.random.default_rng(3), CONTEXT)
    assert np.all(out.source[5] == Source.NONE) and np.all(np.isinf(out.range_m[5]))
    others = np.arange(image.shape[0]) != 5
    np.testing.assert_array_equal(out.range_m[others], image.range_m[others])


def test_crosstalk_adds_noise_returns_in_front():
    image = wall_image(60.0)
    out = noise(
        image, NoiseParams(**{**OFF, "crosstalk_fraction": 0.01}), np.random.default_rng(4), CONTEXT
    )
    talk = out.source == Source.NOISE
    # 1 % of the rays get a pulse, uniform on the open part of the ray (0.5 m to its
    # first hard surface or the rated 100 m), so in front of any target
    expected = 0.01 * image.range_m.size
    assert abs(talk.sum() - expected) < 4 * np.sqrt(expected)
    end = image.open_end_m[talk]
    assert np.all(out.range_m[talk] < end) and np.all(out.range_m[talk] >= 0.5)
    # uniform: on average halfway along the open part
    share = (out.range_m[talk] - 0.5) / (end - 0.5)
    assert share.mean() == pytest.approx(0.5, abs=4 * np.sqrt(1 / 12 / talk.sum()))
    assert np.all(out.intensity[talk] <= 0.1)


def test_dead_beam_outside_the_sensor_is_an_error():
    with pytest.raises(InputError, match="noise.dead_beam.*outside this sensor"):
        noise(wall_image(20.0), NoiseParams(dead_beam=40), np.random.default_rng(0), CONTEXT)
    with pytest.raises(InputError, match="integer"):
        NoiseParams(dead_beam=2.5)
