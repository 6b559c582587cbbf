"""weather: every preset on one 69,440-ray HDL-32E sweep, against the clear pass-through.

The sweep is the analytic highway scene of :mod:`weather.synthetic` (ground,
seven cars, sky); vegetation is placed once per spec, as a scenario would. The
reference is ``apply_weather`` with the ``clear`` spec in the same run (it
builds and validates the output range image), so each ratio says how much
the effects cost on top of that. Lookup tables are warm (they are built once
per parameter set).
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import best_time_s, result
from weather import PRESETS, WeatherContext, apply_weather, parse_spec, place_volumes
from weather.synthetic import highway_scene

#: Every effect at once, heavier than any physical preset (fog, rain and snow together).
EVERYTHING = (
    "fog-25m+rain:rate_mm_h=50,spray_visibility_m=15+snow-2.5mmh+vegetation-dense+sensor-faults"
)


def run() -> list[dict]:
    scene = highway_scene()
    n_rays = scene.image.range_m.size
    seed = np.random.SeedSequence(1)

    def timed(text: str) -> float:
        spec = parse_spec(text)
        # Vegetation is placed once per scene, with the spec's own parameters.
        volumes = (
            place_volumes(scene.road, spec.vegetation, np.random.default_rng(0))
            if spec.vegetation is not None
            else None
        )
        context = WeatherContext(
            world_to_sensor=scene.world_to_sensor, vegetation=volumes, vehicles=scene.vehicles
        )
        return best_time_s(lambda: apply_weather(scene.image, spec, seed, context), repeat=7)

    clear = timed("clear")
    reference = f"clear pass-through, {n_rays} rays"
    entries = [
        result(f"weather_{name}", timed(name), reference, clear, n_rays=n_rays, spec=preset.text)
        for name, preset in PRESETS.items()
    ]
    entries.append(
        result(
            "weather_everything",
            timed(EVERYTHING),
            reference,
            clear,
            n_rays=n_rays,
            spec=EVERYTHING,
        )
    )
    return entries
