"""Simulation frames: traffic step, scene assembly and rendering (raycast, intensity,
detection limit, noise) for the car and the bus rig, against raycasting alone."""

from __future__ import annotations

import numpy as np

from benchmarks.bench_raycast import one_cpu
from benchmarks.harness import best_time_s, result
from scenarios.pipeline import Pipeline
from scenarios.scan import ScanSpec
from sim.raycast import cast_sweep
from sim.traffic import BUSY_HIGHWAY
from sim.traffic.statistics import follow_lane


def _setup(rig: str):
    spec = ScanSpec(
        scenario="highway-traffic",
        rig=rig,
        frames=1,
        seed=0,
        traffic=BUSY_HIGHWAY,
    )
    sim = Pipeline(spec.episode(), closed_loop=False)
    state = sim.traffic.reset(0)
    for _ in range(20):  # let traffic settle around the ego
        state = sim.traffic.step(follow_lane(state, 25.0))
    return sim, state


def bench_rig(rig: str) -> list[dict]:
    sim, state = _setup(rig)
    frame = sim.sense(0, state)
    n_near = len(frame.object_ids)

    def cast_only():
        pose = frame.vehicle_to_world
        from sim.scene import VehicleBox, assemble

        ego = state.ego
        scene = assemble(
            sim.static,
            [
                VehicleBox(
                    a.actor_id, a.x_m, a.y_m, a.yaw_rad, a.length_m, a.width_m, a.height_m, 0.5
                )
                for a in state.actors
                if abs(a.x_m - ego.x_m) < sim.reach_m
            ],
            window=(ego.x_m - sim.reach_m, ego.x_m + sim.reach_m),
        )
        for sensor, mount in zip(sim.rig.sensors, sim.rig.poses, strict=True):
            cast_sweep(scene.primitives.transformed(np.linalg.inv(pose @ mount)), sensor)

    with one_cpu():
        render = best_time_s(lambda: sim.sense(0, state), repeat=5)
        cast = best_time_s(cast_only, repeat=5)
    return [
        result(
            f"frame_render_{rig}",
            render,
            "scene assembly + raycast only",
            cast,
            vehicles_in_reach=n_near,
            points=len(frame.cloud),
        )
    ]


def bench_traffic_step() -> list[dict]:
    sim, state = _setup("car_1x32")
    step = best_time_s(lambda: sim.traffic.step(follow_lane(sim.traffic.state(), 25.0)), repeat=3)
    frame_s = 0.1  # one LiDAR frame at 10 Hz
    return [result("scan_traffic_step_busy_highway", step, "one 10 Hz frame of real time", frame_s)]


def run() -> list[dict]:
    return bench_rig("car_1x32") + bench_rig("bus_6x32") + bench_traffic_step()
