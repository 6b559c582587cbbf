"""Weather and sensor-fault effects on LiDAR range images, acting per ray.

Pure functions on :class:`sim.lidar_data.RangeImage` (the only project import):
fog, rain (with road spray), snow, roadside vegetation and sensor faults,
each with physical parameters, composed from a text spec::

    from weather import WeatherContext, SensorCalibration, apply_weather

    context = WeatherContext(sensor=SensorCalibration(max_range_m=100.0))
    result = apply_weather(image, "fog:visibility_m=50", np.random.SeedSequence(7), context)
    result.image, result.reports

See docs/weather.md for the models, their sources and calibrations.
"""

from sim.lidar_data import SensorCalibration
from weather.context import Vehicles, WeatherContext
from weather.porous import Volumes
from weather.spec import (
    MODELS,
    PRESETS,
    WeatherResult,
    WeatherSpec,
    apply_weather,
    describe_models,
    parse_spec,
)
from weather.vegetation import Roadside, place_volumes

__all__ = [
    "MODELS",
    "PRESETS",
    "Roadside",
    "SensorCalibration",
    "Vehicles",
    "Volumes",
    "WeatherContext",
    "WeatherResult",
    "WeatherSpec",
    "apply_weather",
    "describe_models",
    "parse_spec",
    "place_volumes",
]
