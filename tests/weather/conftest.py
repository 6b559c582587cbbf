"""Analytic scenes for the weather tests (no raycaster): see weather.synthetic."""

import numpy as np
import pytest

from sim.lidar_data import RangeImage
from weather import WeatherContext, parse_spec, place_volumes
from weather.synthetic import hdl32e_geometry, highway_scene


@pytest.fixture(scope="session")
def highway():
    """The HDL-32E highway sweep (32 x 2170): ground, seven cars, sky."""
    return highway_scene()


@pytest.fixture(scope="session")
def highway_context(highway):
    """Context with dense roadside vegetation placed once, and the moving cars."""
    volumes = place_volumes(
        highway.road, parse_spec("vegetation-dense").vegetation, np.random.default_rng(0)
    )
    return WeatherContext(
        world_to_sensor=highway.world_to_sensor, vegetation=volumes, vehicles=highway.vehicles
    )


@pytest.fixture(scope="session")
def sky():
    """An HDL-32E sweep with no returns at all."""
    el, az = hdl32e_geometry()
    shape = az.shape
    return RangeImage(
        np.full(shape, np.inf), np.zeros(shape), np.zeros(shape), np.full(shape, -1), el, az
    )


def assert_same_returns(a: RangeImage, b: RangeImage) -> None:
    """Bit-for-bit equality of the per-ray arrays."""
    for name in ("range_m", "intensity", "source", "object_id"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y), name
