"""sim.traffic: steps per second of HighwayTraffic.step with 20 and 50 vehicles.

Reference: highway-env's own ``env.step`` (``highway-v0`` made by gymnasium)
on the configuration :func:`sim.traffic.highway_config` gives it, with the
same ego command. Both spawn their traffic their own way and integrate the
same dynamics; ``env.step`` also builds an observation and a reward.
"""

from __future__ import annotations

import numpy as np

from benchmarks.harness import best_time_s, result
from sim.traffic import HighwayTraffic, RandomTraffic, TrafficConfig, highway_config


def bench_step(vehicles: int) -> dict:
    import gymnasium
    import highway_env  # noqa: F401  (registers highway-v0)

    config = TrafficConfig(vehicles_count=vehicles, lanes_count=4)
    traffic = HighwayTraffic(config)
    traffic.reset(seed=0)
    ours = best_time_s(lambda: traffic.step(0.0), repeat=3)

    env = gymnasium.make(
        "highway-v0", config=highway_config(config, RandomTraffic()), disable_env_checker=True
    )
    env.reset(seed=0)
    lo, hi = config.accel_range_mps2
    zero_accel = np.array([2.0 * (0.0 - lo) / (hi - lo) - 1.0])  # ContinuousAction's input
    raw = best_time_s(lambda: env.step(zero_accel), repeat=3)
    env.close()
    return result(
        f"traffic_step_{vehicles}_vehicles",
        1.0 / ours,
        f"highway-env env.step, same config, {vehicles} vehicles",
        1.0 / raw,
        unit="steps/s",
        vehicles=vehicles,
        lanes=config.lanes_count,
        simulation_hz=config.simulation_hz,
        policy_hz=config.policy_hz,
    )


def run() -> list[dict]:
    return [bench_step(20), bench_step(50)]
