"""Fidelity tables: simulated scans against the real KITTI frames, and the weather's physics.

    python -m scenarios.fidelity --kitti ../shared/data/kitti_real --weather [--json]

The README's fidelity tables are this command's output.

Without ``--sim`` the labelled frames are first replayed with the ``hdl64e``
sensor (:func:`scenarios.replay.replay_dataset`, what ``adathresh replay-kitti``
writes) into a temporary directory, once per seed 0 .. ``--seeds`` - 1: the
scans of all replays are pooled and their object counts averaged. Real and
simulated scans are then read from ``velodyne/*.bin`` and measured by the
same code:

* **Ground per open ray.** Each scan's ground plane is fitted (least squares
  on the points 3-25 m away, iterated from the most populated height). Each
  ring is cut into 1-degree azimuth bins; a bin's ground crossing is where
  its direction (the ring's fitted elevation there) meets the plane. A bin
  is *open* when no point other than ground lies nearer than its crossing;
  its rays are the sensor's firings in one degree (measured from the scan's
  azimuth steps), its ground returns the points within
  ``GROUND_TOLERANCE_M`` of the plane. The table gives P(ground | open ray)
  = ground returns / rays of the open bins, per 10 m bin of the crossing's
  horizontal distance. The replay is a flat plane without the real scenes'
  buildings, so compare per open ray, not ground counts.
* **Intensity.** Median, 95th percentile and share of zeros of all points,
  per range bin.
* **Points per object.** Points inside each labelled box
  (:func:`sim.kitti_scenes.density_rows`), real and simulated.

Rings: a KITTI scan stores its points laser by laser, each laser sweeping
once from the scan's start azimuth, so the ring of a point is the number of
full turns of the unwrapped azimuth since the first point (the method of
``shared/data/kitti_real/README.md``). A simulated scan leaves out whole
rings that return nothing (sky), where that count fails; its rings are read
from the ``ring`` field of ``points/*.npz`` written beside the scan.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adathresh.kitti.io import frame_ids, read_calib, read_labels, read_velodyne
from adathresh.types import InputError
from scenarios.formatting import table
from sim.kitti_scenes import density_rows
from sim.lidar_data import SOURCE_NAMES

N_BINS = 360
"""Azimuth bins per ring, over which a ray is open or blocked."""

GROUND_TOLERANCE_M = 0.3
"""Distance from the fitted plane within which a point counts as ground."""

CROSSING_BINS_M = tuple(range(10, 110, 10))
INTENSITY_BINS_M = (0, 10, 20, 30, 40, 50, 60, 80, 120)
SEEDS = 16
"""Replays averaged by default (each draws its own paint, noise and detections)."""

NEAR_OBJECT_M = 45.0
"""Objects nearer than this must match the real counts within 30 %, farther within 2x on average."""


@dataclass(frozen=True)
class Scan:
    """One scan as read from disk: points (n, 3), intensity (n,), ring (n,)."""

    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray


def rings_from_order(xyz: np.ndarray) -> np.ndarray:
    """Ring of each point of a KITTI scan from the storage order (full turns since the first).

    Parameters
    ----------
    xyz : ndarray, shape (n, 3)

    Returns
    -------
    ndarray of int, shape (n,)
    """
    if not len(xyz):
        return np.zeros(0, dtype=np.int64)
    turn = np.unwrap(np.arctan2(xyz[:, 1], xyz[:, 0]).astype(np.float64))
    return np.floor((turn - turn[0]) / (2 * math.pi)).astype(np.int64)


def read_scan(root: Path, frame_id: str) -> Scan:
    """A scan of ``root/velodyne``; rings from ``points/*.npz`` when it exists, else the order."""
    scan = read_velodyne(root / "velodyne" / f"{frame_id}.bin")
    xyz, intensity = scan[:, :3].astype(np.float64), scan[:, 3].astype(np.float64)
    npz = root / "points" / f"{frame_id}.npz"
    if npz.is_file():
        with np.load(npz) as data:
            ring = data["ring"].astype(np.int64)
        if len(ring) != len(xyz):
            raise InputError(f"{npz}: {len(ring)} rings for {len(xyz)} points in velodyne/")
    else:
        ring = rings_from_order(xyz)
    return Scan(xyz, intensity, ring)


def ground_plane(xyz: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Coefficients (a, b, c) of the ground ``z = a x + b y + c``.

    Least squares on the points 3-25 m away within a shrinking band around
    the current plane, starting from the most populated 5 cm height layer
    below the sensor.
    """
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    near = xyz[(r > 3.0) & (r < 25.0) & (xyz[:, 2] < 0.0)]
    if len(near) < 100:
        raise InputError("ground plane: fewer than 100 points below the sensor within 3-25 m")
    counts, edges = np.histogram(near[:, 2], bins=np.arange(near[:, 2].min(), 0.05, 0.05))
    coef = np.array([0.0, 0.0, edges[np.argmax(counts)] + 0.025])
    for band in np.linspace(0.5, 0.15, iterations):
        height = near[:, 2] - near[:, :2] @ coef[:2] - coef[2]
        pick = near[np.abs(height) < band]
        design = np.column_stack([pick[:, 0], pick[:, 1], np.ones(len(pick))])
        coef = np.linalg.lstsq(design, pick[:, 2], rcond=None)[0]
    return coef


def _ring_elevation(xyz, azimuth, minimum=20):
    """Elevation model ``e0 + e1 cos(az) + e2 sin(az)`` (radians) of one ring, or None."""
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    far = r > 5.0
    if far.sum() < minimum:
        return None
    el = np.arctan2(xyz[far, 2], r[far])
    design = np.column_stack([np.ones(far.sum()), np.cos(azimuth[far]), np.sin(azimuth[far])])
    return np.linalg.lstsq(design, el, rcond=None)[0]


def firings_per_turn(scan: Scan) -> float:
    """Firings per turn and laser: 2 pi over the mean step between neighbours of a ring.

    Only steps of 0.05-0.25 deg count (no return missing in between), so the
    HDL-64E's occasional half steps are included and dropouts are not.
    """
    azimuth = np.degrees(np.arctan2(scan.xyz[:, 1], scan.xyz[:, 0]))
    step = np.diff(azimuth)[np.diff(scan.ring) == 0]
    regular = step[(step > 0.05) & (step < 0.25)]
    if len(regular) < 100:
        raise InputError("scan: too few neighbouring returns to measure the azimuth step")
    return 360.0 / float(regular.mean())


def open_rays(scan: Scan, tolerance_m: float = GROUND_TOLERANCE_M):
    """Ground crossing, openness and ground returns per ring and 1-degree azimuth bin.

    A bin is open when no point other than ground lies nearer than its
    crossing; its rays are ``firings_per_turn / 360`` (the ring's firings in
    one degree), its ground returns the ground points in it.

    Returns
    -------
    crossing_m : ndarray, shape (k,)
        Horizontal distance of each downward bin's ground crossing.
    rays : ndarray, shape (k,)
        Rays of each open bin (0 for blocked bins).
    ground : ndarray, shape (k,)
        Ground returns in each open bin.
    """
    coef = ground_plane(scan.xyz)
    tilt = math.sqrt(1.0 + coef[0] ** 2 + coef[1] ** 2)
    height = (scan.xyz[:, 2] - scan.xyz[:, :2] @ coef[:2] - coef[2]) / tilt
    on_ground = np.abs(height) < tolerance_m
    azimuth = np.arctan2(scan.xyz[:, 1], scan.xyz[:, 0])
    column = np.minimum(((azimuth + math.pi) * N_BINS / (2 * math.pi)).astype(np.int64), N_BINS - 1)
    horizontal = np.hypot(scan.xyz[:, 0], scan.xyz[:, 1])
    centre = -math.pi + (np.arange(N_BINS) + 0.5) * 2 * math.pi / N_BINS
    rays_per_bin = firings_per_turn(scan) / N_BINS
    out = ([], [], [])
    for ring in np.unique(scan.ring):
        pick = scan.ring == ring
        model = _ring_elevation(scan.xyz[pick], azimuth[pick])
        if model is None:
            continue
        el = model[0] + model[1] * np.cos(centre) + model[2] * np.sin(centre)
        # The ray t (cos el cos az, cos el sin az, sin el) meets z = a x + b y + c.
        slope = np.sin(el) - np.cos(el) * (coef[0] * np.cos(centre) + coef[1] * np.sin(centre))
        with np.errstate(divide="ignore"):
            t = coef[2] / slope
        down = t > 0
        crossing = np.where(down, t * np.cos(el), np.inf)
        col, dist, ground = column[pick], horizontal[pick], on_ground[pick]
        blocked = np.zeros(N_BINS, dtype=bool)
        blocked[col[~ground & (dist < crossing[col] - tolerance_m)]] = True
        returns = np.bincount(col[ground], minlength=N_BINS)
        is_open = down & ~blocked
        out[0].append(crossing[down])
        out[1].append(np.where(is_open, rays_per_bin, 0.0)[down])
        out[2].append(np.where(is_open, returns, 0)[down])
    if not out[0]:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return tuple(np.concatenate(part) for part in out)


def ground_probability(scans: list[Scan], bins=CROSSING_BINS_M) -> dict:
    """P(ground | open ray) per crossing bin: pooled over the scans, and each scan's.

    Returns
    -------
    dict
        ``bins_m`` (pairs), ``pooled`` and ``per_scan`` (list per scan), None where
        a bin has fewer than 20 open rays.
    """
    edges = np.asarray(bins, dtype=float)
    per_scan, totals = [], np.zeros((2, len(edges) - 1))
    for scan in scans:
        crossing, rays, ground = open_rays(scan)
        k = np.digitize(crossing, edges) - 1
        inside = (k >= 0) & (k < len(edges) - 1)
        n_open = np.bincount(k[inside], rays[inside], minlength=len(edges) - 1)
        n_ground = np.bincount(k[inside], ground[inside], minlength=len(edges) - 1)
        totals += (n_open, n_ground)
        per_scan.append([g / n if n >= 20 else None for n, g in zip(n_open, n_ground, strict=True)])
    pooled = [g / n if n >= 20 else None for n, g in zip(*totals, strict=True)]
    return {
        "bins_m": [[float(a), float(b)] for a, b in zip(edges[:-1], edges[1:], strict=True)],
        "pooled": pooled,
        "per_scan": per_scan,
    }


def intensity_statistics(scans: list[Scan], bins=INTENSITY_BINS_M) -> dict:
    """Median, 95th percentile and share of zero intensities, overall and per range bin."""
    intensity = np.concatenate([s.intensity for s in scans])
    r = np.concatenate([np.linalg.norm(s.xyz, axis=1) for s in scans])

    def stats(values):
        if not len(values):
            return None
        return {
            "n": int(len(values)),
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
            "zero": float(np.mean(values == 0)),
        }

    edges = np.asarray(bins, dtype=float)
    return {
        "all": stats(intensity),
        "bins_m": [[float(a), float(b)] for a, b in zip(edges[:-1], edges[1:], strict=True)],
        "by_range": [
            stats(intensity[(r >= a) & (r < b)]) for a, b in zip(edges[:-1], edges[1:], strict=True)
        ],
    }


def object_counts(kitti: Path, sims: list[Path], ids: list[str]) -> list[dict]:
    """Points on each labelled object, real and simulated (mean over ``sims``), by range."""
    rows = []
    for fid in ids:
        objects = read_labels(kitti / "label_2" / f"{fid}.txt", with_score=False)
        calib = read_calib(kitti / "calib" / f"{fid}.txt")
        real = read_velodyne(kitti / "velodyne" / f"{fid}.bin")[:, :3]
        runs = [
            density_rows(
                fid, objects, calib, real, read_velodyne(sim / "velodyne" / f"{fid}.bin")[:, :3]
            )
            for sim in sims
        ]
        for row, *others in zip(*runs, strict=True):
            rows.append({**row, "sim": float(np.mean([row["sim"]] + [o["sim"] for o in others]))})
    return sorted(rows, key=lambda r: r["range_m"])


VEHICLE_TYPES = ("Car", "Van", "Truck", "Tram")


def object_summary(rows: list[dict], near_m: float = NEAR_OBJECT_M) -> dict:
    """Over the vehicles: largest relative error below ``near_m``, geometric-mean ratio beyond."""
    rows = [r for r in rows if r["type"] in VEHICLE_TYPES]
    ratios = [(r["range_m"], r["sim"] / r["real"]) for r in rows if r["real"] and r["sim"]]
    near = [q for d, q in ratios if d < near_m]
    far = [q for d, q in ratios if d >= near_m]
    return {
        "near_max_error": max((abs(q - 1.0) for q in near), default=None),
        "far_geometric_mean": float(np.exp(np.mean(np.log(far)))) if far else None,
        "missing": sum(1 for r in rows if r["real"] and not r["sim"]),
    }


def measure(kitti_root, sim_roots) -> dict:
    """Every table of the module docstring for the frames all roots have.

    ``sim_roots`` are one or more replays (e.g. one per seed): their scans are
    pooled, their object counts averaged.
    """
    kitti, sims = Path(kitti_root), [Path(p) for p in sim_roots]
    ids = [
        f
        for f in frame_ids(sims[0] / "velodyne", ".bin")
        if all((root / "velodyne" / f"{f}.bin").is_file() for root in [kitti, *sims])
    ]
    if not ids:
        raise InputError(f"{kitti}/velodyne and {sims[0]}/velodyne have no frame in common")
    real = [read_scan(kitti, f) for f in ids]
    simulated = [read_scan(sim, f) for sim in sims for f in ids]
    rows = object_counts(kitti, sims, ids)
    return {
        "frames": ids,
        "seeds": len(sims),
        "ground": {"real": ground_probability(real), "sim": ground_probability(simulated)},
        "intensity": {"real": intensity_statistics(real), "sim": intensity_statistics(simulated)},
        "objects": rows,
        "object_summary": object_summary(rows),
    }


def _p(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def _span(values) -> str:
    known = [v for v in values if v is not None]
    return f"{min(known):.2f}-{max(known):.2f}" if known else "-"


def format_tables(result: dict) -> str:
    """The tables of :func:`measure` as Markdown."""
    g = result["ground"]
    bins = [f"{a:.0f}-{b:.0f} m" for a, b in g["real"]["bins_m"]]
    out = [
        "P(ground | open ray) by ground crossing (per-scan range; pooled):",
        "",
        table(
            ["", *bins],
            [
                ["real, per scan", *(_span(c) for c in zip(*g["real"]["per_scan"], strict=True))],
                ["real, pooled", *map(_p, g["real"]["pooled"])],
                ["sim, per scan", *(_span(c) for c in zip(*g["sim"]["per_scan"], strict=True))],
                ["sim, pooled", *map(_p, g["sim"]["pooled"])],
            ],
        ),
        "",
        "Intensity of all points (median / p95 / share of zeros):",
        "",
    ]
    it = result["intensity"]
    rbins = ["all", *(f"{a:.0f}-{b:.0f} m" for a, b in it["real"]["bins_m"])]

    def cells(stats):
        entries = [stats["all"], *stats["by_range"]]
        return [
            "-" if s is None else f"{s['median']:.2f} / {s['p95']:.2f} / {100 * s['zero']:.0f} %"
            for s in entries
        ]

    out += [
        table(["", *rbins], [["real", *cells(it["real"])], ["sim", *cells(it["sim"])]]),
        "",
        "Points inside each labelled box:",
        "",
        table(
            ["frame", "type", "range [m]", "real", "sim", "sim/real"],
            [
                [
                    r["frame"],
                    r["type"],
                    f"{r['range_m']:.1f}",
                    r["real"],
                    f"{r['sim']:.1f}",
                    f"{r['sim'] / r['real']:.2f}" if r["real"] else "-",
                ]
                for r in result["objects"]
            ],
            "llrrrr",
        ),
    ]
    s = result["object_summary"]
    out.append(
        f"\nvehicles: largest error below {NEAR_OBJECT_M:.0f} m: "
        + ("-" if s["near_max_error"] is None else f"{100 * s['near_max_error']:.0f} %")
        + f"; geometric mean of sim/real beyond: {_p(s['far_geometric_mean'])}"
        + (f"; {s['missing']} objects without simulated points" if s["missing"] else "")
    )
    return "\n".join(out) + "\n"


def replay_and_measure(kitti_root, sensor: str = "hdl64e", seeds: int = SEEDS) -> dict:
    """Replay the frames of ``kitti_root`` with seeds 0 .. seeds - 1 and :func:`measure` them."""
    from scenarios.replay import replay_dataset

    with tempfile.TemporaryDirectory() as tmp:
        roots = [Path(tmp) / f"replay-{seed}" for seed in range(seeds)]
        for seed, root in enumerate(roots):
            replay_dataset(kitti_root, sensor, root, seed)
        return measure(kitti_root, roots)


# -- weather: physically possible returns and intensities, per model ------------------------

WEATHER_SPECS = (
    "clear",
    "fog:visibility_m=50",
    "rain:rate_mm_h=25",
    "snow:rate_mm_h=2.5",
    "vegetation-dense",
    "storm",
)
"""The specs of the weather tables (the issue's, and the clear reference)."""

BELOW_ROAD_M = 0.3
"""A point this far below the road counts as below it (range noise is cm)."""


def blocked_by_body(
    rig,
    sensor_to_vehicle: np.ndarray,
    directions: np.ndarray,
    max_range_m: float = np.inf,
    shape: str = "box",
) -> np.ndarray:
    """Rays that meet the carrying vehicle's body within ``max_range_m`` (slab tests).

    Parameters
    ----------
    rig : sim.lidar.Rig
    sensor_to_vehicle : ndarray, shape (4, 4)
        The sensor's mount.
    directions : ndarray, shape (..., 3)
        Unit ray directions in the sensor frame.
    max_range_m : float
    shape : str
        The body's shape (:data:`sim.scene.BODY_SHAPES`): its boxes are
        tested one by one (a car's hood is lower than its cabin).

    Returns
    -------
    ndarray of bool, shape (...)
    """
    from sim.scene import BODY_SHAPES, body_parts

    size = (rig.vehicle_length_m, rig.vehicle_width_m, rig.vehicle_height_m)
    parts = body_parts((-rig.reference_x_m, 0.0), size, 0.0, BODY_SHAPES[shape])
    d = directions @ sensor_to_vehicle[:3, :3].T
    origin = sensor_to_vehicle[:3, 3]
    blocked = np.zeros(d.shape[:-1], bool)
    for centre, half, _ in parts:  # level parts, yaw 0 in the vehicle frame
        centre, half = np.asarray(centre), np.asarray(half)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (centre - half - origin) / d
            t2 = (centre + half - origin) / d
        t_in = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_out = np.nanmin(np.maximum(t1, t2), axis=-1)
        blocked |= (t_out >= np.maximum(t_in, 0.0)) & (t_in <= max_range_m)
    return blocked


def weather_tables(rig: str = "car_1x32", frames: int = 3, seed: int = 0) -> dict:
    """Points per weather spec that no sensor can return, and intensities per source.

    ``adathresh scan --scenario highway-traffic --rig RIG --frames 3 --seed 0
    --weather SPEC`` for each of :data:`WEATHER_SPECS`, measured on its sweeps:
    returns beyond the rated range, more than :data:`BELOW_ROAD_M` below the
    road, on rays that the carrying vehicle's body blocks, and the median,
    95th percentile and share of zeros of the intensity per source.
    """
    from scenarios.pipeline import Pipeline
    from scenarios.scan import ScanSpec

    out = {"rig": rig, "frames": frames, "seed": seed, "specs": {}}
    for spec in WEATHER_SPECS:
        scan = ScanSpec(scenario="highway-traffic", rig=rig, frames=frames, seed=seed, weather=spec)
        simulation = Pipeline(scan.episode(), closed_loop=False)
        counts = {"points": 0, "beyond_range": 0, "below_road": 0, "on_blocked_rays": 0}
        intensity: dict[str, list] = {}
        for frame in simulation.sweeps():
            for image, mount in zip(frame.images, simulation.rig.poses, strict=True):
                hit = image.hit
                cloud = image.to_points()
                counts["points"] += len(cloud)
                far = image.range_m[hit] > image.calibration.max_range_m
                counts["beyond_range"] += int(far.sum())
                z = cloud.xyz_m[:, 2].astype(float) + frame.vehicle_to_world[2, 3]
                counts["below_road"] += int(np.count_nonzero(z < -BELOW_ROAD_M))
                shape = simulation.ego_body(frame.state).shape
                blocked = blocked_by_body(simulation.rig, mount, image.directions(), shape=shape)
                counts["on_blocked_rays"] += int(np.count_nonzero(hit & blocked))
                for code in np.unique(image.source[hit]):
                    name = SOURCE_NAMES[int(code)]
                    intensity.setdefault(name, []).append(image.intensity[image.source == code])
        out["specs"][spec] = {
            **counts,
            "intensity": {
                name: _distribution(np.concatenate(parts)) for name, parts in intensity.items()
            },
        }
    return out


def _distribution(values: np.ndarray) -> dict:
    return {
        "n": int(len(values)),
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "zero": float(np.mean(values == 0)),
    }


def format_weather(result: dict) -> str:
    """The weather tables as Markdown."""
    specs = result["specs"]
    head = (
        f"`adathresh scan --scenario highway-traffic --rig {result['rig']} "
        f"--frames {result['frames']} --seed {result['seed']} --weather SPEC`, every sweep:"
    )
    rows = [
        [f"`{spec}`", c["points"], c["beyond_range"], c["below_road"], c["on_blocked_rays"]]
        for spec, c in specs.items()
    ]
    sources = sorted({name for c in specs.values() for name in c["intensity"]})
    cells = []
    for spec, c in specs.items():
        line = [f"`{spec}`"]
        for name in sources:
            d = c["intensity"].get(name)
            line.append(
                "-"
                if d is None
                else f"{d['median']:.3f} / {d['p95']:.3f} / {100 * d['zero']:.0f} %"
            )
        cells.append(line)
    return (
        "\n".join(
            [
                head,
                "",
                table(
                    [
                        "weather",
                        "points",
                        "beyond the rated range",
                        f"more than {BELOW_ROAD_M} m below the road",
                        "on rays the ego's body blocks",
                    ],
                    rows,
                ),
                "",
                "Intensity per source (median / p95 / share of zeros):",
                "",
                table(["weather", *sources], cells),
            ]
        )
        + "\n"
    )


SKY_SPECS = (
    "fog:visibility_m=300",
    "fog:visibility_m=100",
    "fog:visibility_m=50",
    "fog:visibility_m=25",
    "rain:rate_mm_h=2.5",
    "rain:rate_mm_h=10",
    "rain:rate_mm_h=50",
    "snow:rate_mm_h=0.5",
    "snow:rate_mm_h=1.5",
    "snow:rate_mm_h=2.5",
)


def sky_clutter(seed: int = 0) -> dict:
    """Per spec: the share of an HDL-32E's rays without a target that return clutter, and where.

    On the rays of ``sim.lidar.hdl32e`` with nothing within range (the
    calibration of the simulated car rig), one sweep per spec.
    """
    from sim.lidar import hdl32e
    from sim.lidar_data import RangeImage
    from weather import WeatherContext, apply_weather

    sensor = hdl32e()
    shape = (sensor.n_beams, sensor.n_azimuth)
    sky = RangeImage(
        np.full(shape, np.inf),
        np.zeros(shape),
        np.zeros(shape),
        np.full(shape, -1),
        sensor.elevation_deg,
        sensor.ray_azimuth_deg(),
        calibration=sensor.calibration,
    )
    out = {}
    for spec in SKY_SPECS:
        image = apply_weather(sky, spec, np.random.SeedSequence(seed), WeatherContext()).image
        r = image.range_m[image.hit]
        out[spec] = {
            "share": float(np.mean(image.hit)),
            "median_m": float(np.median(r)) if len(r) else None,
            "p99_m": float(np.percentile(r, 99)) if len(r) else None,
        }
    return out


def format_sky(result: dict) -> str:
    rows = [
        [
            f"`{spec}`",
            f"{100 * v['share']:.2f} %",
            "-" if v["median_m"] is None else f"{v['median_m']:.2f}",
            "-" if v["p99_m"] is None else f"{v['p99_m']:.2f}",
        ]
        for spec, v in result.items()
    ]
    return (
        "Rays of an HDL-32E without a target (sky) that return clutter:\n\n"
        + table(["weather", "rays with clutter", "median range [m]", "99th percentile [m]"], rows)
        + "\n"
    )


def fog_crossover() -> str:
    """The fog model's closed forms for the HDL-32E, per visibility, as a Markdown table."""
    from scipy.special import ndtr

    from sim.lidar import hdl32e
    from weather.fog import FogParams, crossover_range_m, median_fog_margin, pulse_sigma

    cal = hdl32e().calibration
    rows = []
    for visibility in (600.0, 300.0, 150.0, 100.0, 50.0, 25.0, 15.0):
        params = FogParams(visibility_m=visibility)
        q = median_fog_margin(params, cal)
        share = 1.0 - ndtr(np.log(1.0 / q) / pulse_sigma(params))
        signal = np.array([1.0, 0.3, 0.1])
        cross = crossover_range_m(signal, params, cal)
        limit = cal.range_at_margin(signal, params.extinction_per_m)
        rows.append(
            [
                f"{visibility:g} m",
                f"{params.extinction_per_m:.4f}",
                f"{q:.3f}",
                f"{100 * share:.1f} %",
                " / ".join(f"{x:.0f}" for x in cross),
                " / ".join(f"{x:.0f}" for x in limit),
            ]
        )
    header = [
        "visibility",
        "alpha (1/m)",
        "median fog margin",
        "sky rays with fog",
        "R* for s = 1 / 0.3 / 0.1 (m)",
        "R_det for s = 1 / 0.3 / 0.1 (m)",
    ]
    return "Fog on the HDL-32E, closed forms:\n\n" + table(header, rows) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m scenarios.fidelity", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--kitti", type=Path, help="real KITTI root (velodyne/, label_2/, calib/): replay tables"
    )
    parser.add_argument(
        "--sim", type=Path, nargs="+", help="replay-kitti outputs (default: replay now)"
    )
    parser.add_argument("--sensor", default="hdl64e")
    parser.add_argument("--seeds", type=int, default=SEEDS, help="replays to average (default 16)")
    parser.add_argument("--weather", action="store_true", help="the weather tables (car_1x32)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.kitti is None and not args.weather:
        parser.error("give --kitti DIR, --weather or both")
    result = {}
    try:
        if args.kitti is not None:
            result["replay"] = (
                measure(args.kitti, args.sim)
                if args.sim
                else replay_and_measure(args.kitti, args.sensor, args.seeds)
            )
        if args.weather:
            result["weather"] = weather_tables()
            result["sky"] = sky_clutter()
    except InputError as error:
        sys.stderr.write(f"error: {error}\n")
        return 2
    if args.json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        parts = []
        if "replay" in result:
            parts.append(format_tables(result["replay"]))
        if "weather" in result:
            parts += [format_weather(result["weather"]), format_sky(result["sky"]), fog_crossover()]
        sys.stdout.write("\n".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
