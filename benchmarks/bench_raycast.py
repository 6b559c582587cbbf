"""Raycasting: one sweep of a 50-car highway scene per backend, and the six-sensor bus rig.

Runs on one CPU (the process is pinned while it runs, where the OS allows):
episodes run in parallel, so a sweep gets one core, and pinning also keeps
Embree's thread pool to one thread. Targets: numba sweep <= 2 ms, Embree
>= 5x slower (build + cast), bus rig frame <= 15 ms.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from benchmarks.harness import best_time_s, calibration_s, result
from sim.lidar import bus_6x32, car_1x32
from sim.raycast import culled, embree, reference
from sim.raycast.primitives import Primitives

LANES_Y_M = (-3.5, 0.0, 3.5, 7.0)
CAR_HALF_M = (2.25, 0.9, 0.75)


def highway_scene(rng: np.random.Generator, n_cars: int = 50, ego_clear_m=(-16.0, 22.0)):
    """A straight 4-lane highway in the vehicle frame (ground z = 0, ego lane y = 0).

    ``n_cars`` cars (4.5 x 1.8 x 1.5 m) on 14 m slots within +-100 m (none in the
    ego lane within ``ego_clear_m``), two guardrails along the road edges and 20 lamp
    poles behind them. Tags: ground 0, cars 1.., rails 100.., poles 200...
    """
    slot_x = np.arange(-98.0, 99.0, 14.0)
    lane_y = np.repeat(LANES_Y_M, len(slot_x))
    x = np.tile(slot_x, len(LANES_Y_M))
    free = (lane_y != 0.0) | (x < ego_clear_m[0]) | (x > ego_clear_m[1])
    pick = rng.choice(np.flatnonzero(free), n_cars, replace=False)
    x = x[pick] + rng.uniform(-3.0, 3.0, n_cars)
    y = lane_y[pick] + rng.uniform(-0.3, 0.3, n_cars)
    yaw = rng.uniform(-0.03, 0.03, n_cars)
    cars = [((x[i], y[i], CAR_HALF_M[2]), CAR_HALF_M, yaw[i], 1 + i) for i in range(n_cars)]
    rails = [((0.0, yi, 0.4), (100.0, 0.15, 0.4), 0.0, 100 + i) for i, yi in enumerate((-5.6, 9.1))]
    pole_xy = [(px, py) for px in np.linspace(-90.0, 90.0, 10) for py in (-6.5, 10.0)]
    poles = [(xy, (0.0, 8.0), 0.1, 200 + i) for i, xy in enumerate(pole_xy)]
    return Primitives.build(0.0, 0, cars + rails, poles)


@contextlib.contextmanager
def one_cpu():
    """Pin this thread (and the threads it starts) to one CPU, where the OS supports it."""
    if not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def bench_sweep(world: Primitives) -> list[dict]:
    rig = car_1x32()
    sensor, pose = rig.sensors[0], rig.poses[0]
    prims = world.transformed(np.linalg.inv(pose))
    dirs = reference.sweep_directions(sensor).reshape(-1, 3)
    numba_s = best_time_s(lambda: culled.cast_sweep(prims, sensor))
    numpy_s = best_time_s(lambda: reference.cast_sweep(prims, sensor), repeat=3)
    embree_s = best_time_s(lambda: embree.cast_sweep(prims, sensor))
    ground_r = 1.01 * sensor.max_range_m
    build_s = best_time_s(
        lambda: embree.EmbreeScene.from_primitives(prims, ground_radius_m=ground_r)
    )
    scene = embree.EmbreeScene.from_primitives(prims, ground_radius_m=ground_r)
    cast_s = best_time_s(lambda: scene.cast(dirs, max_range_m=sensor.max_range_m))
    info = {
        "sensor": sensor.name,
        "rays": sensor.n_rays,
        "primitives": 1 + world.n_boxes + world.n_cylinders,
    }
    embree_ref = "Embree build + cast, same sweep"
    return [
        result(
            "raycast_numba_hdl32e_sweep",
            numba_s,
            embree_ref,
            embree_s,
            target_s=2e-3,
            embree_over_numba=embree_s / numba_s,
            **info,
        ),
        result("raycast_embree_hdl32e_sweep", embree_s, "numba, same sweep", numba_s, **info),
        result("raycast_embree_build", build_s, embree_ref, embree_s, **info),
        result("raycast_embree_cast", cast_s, embree_ref, embree_s, **info),
        result(
            "raycast_numpy_reference_hdl32e_sweep",
            numpy_s,
            "numba, same sweep",
            numba_s,
            **info,
        ),
    ]


def bench_bus_rig(world: Primitives) -> list[dict]:
    rig = bus_6x32()
    # The bus's own body (its centre lies -reference_x_m ahead of the vehicle origin):
    # the roof sensors sit above it, so it covers every column of their lower beams.
    height = rig.vehicle_height_m
    body_center = [[-rig.reference_x_m, 0.0, height / 2]]
    body_half = [[rig.vehicle_length_m / 2, rig.vehicle_width_m / 2, height / 2]]
    world = Primitives(
        world.ground_z,
        world.ground_tag,
        np.vstack([world.box_center, body_center]),
        np.vstack([world.box_half, body_half]),
        np.append(world.box_yaw, 0.0),
        np.append(world.box_tag, 999),
        world.cyl_center,
        world.cyl_z,
        world.cyl_radius,
        world.cyl_tag,
    )
    world_to_sensor = [np.linalg.inv(p) for p in rig.poses]

    def frame():
        for sensor, to_sensor in zip(rig.sensors, world_to_sensor, strict=True):
            culled.cast_sweep(world.transformed(to_sensor), sensor)

    one = rig.sensors[0]
    single_prims = world.transformed(world_to_sensor[0])
    single_s = best_time_s(lambda: culled.cast_sweep(single_prims, one))
    frame_s = best_time_s(frame)
    return [
        result(
            "raycast_bus_6x32_frame",
            frame_s,
            "numba, one vlp32c sweep of the frame (no scene update)",
            single_s,
            target_s=15e-3,
            rays=sum(s.n_rays for s in rig.sensors),
        )
    ]


def run() -> list[dict]:
    world = highway_scene(np.random.default_rng(0))
    with one_cpu():
        entries = bench_sweep(world) + bench_bus_rig(world)
        calibration = calibration_s()
    for entry in entries:
        entry["numpy_sort_1e6_s_pinned"] = calibration
    return entries
