"""The figures of docs/weather.md: every weather model before and after, on one sweep.

    python -m scenarios.weather_figures -o docs/figures

Each figure shows the analytic HDL-32E highway sweep of
:mod:`weather.synthetic` (ground, seven cars, sky; roadside vegetation
placed once) from above before and after the effect, points coloured by
``source``, and the number of returns per source against range. One more
figure draws the fog model's margins against range and the crossover.

Every figure is drawn from a small table of numbers (:func:`figure_numbers`:
returns per source before and after, the range histograms, the crossover
ranges), written beside it as ``<stem>.json``. The tests recompute those
tables with the current code and compare, so a figure that no longer shows
what the code does fails ``make test`` until ``make docs`` redraws it.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

from adathresh.atomic import write_json_atomic
from adathresh.plots import pyplot, save_figure
from scenarios.formatting import significant
from sim.lidar_data import RangeImage, Source
from weather import WeatherContext, apply_weather, parse_spec, place_volumes
from weather.fog import FogParams, crossover_range_m, median_fog_margin
from weather.synthetic import highway_scene

log = logging.getLogger(__name__)

COLOURS = {
    Source.GROUND: "#b0a48c",
    Source.VEHICLE: "#1f5fbf",
    Source.VEGETATION: "#2e9e3a",
    Source.STRUCTURE: "#444444",
    Source.FOG: "#e0790b",
    Source.RAIN: "#17becf",
    Source.SNOW: "#9467bd",
    Source.NOISE: "#d62728",
}

#: (file stem, spec, title) of the before/after figures.
FIGURES = (
    ("weather_fog", "fog-50m", "Fog, visibility 50 m (fog-50m)"),
    (
        "weather_rain",
        "rain:rate_mm_h=25,spray_visibility_m=15",
        "Rain 25 mm/h with road spray (visibility 15 m in the plumes)",
    ),
    ("weather_snow", "snow-1.5mmh", "Snowfall 1.5 mm/h water equivalent (snow-1.5mmh)"),
    (
        "weather_vegetation",
        "vegetation-dense",
        "Dense roadside bushes and hedges (vegetation-dense)",
    ),
    (
        "weather_noise",
        "noise:range_sigma_m=0.05,dropout_fraction=0.05,dead_beam=19,crosstalk_fraction=0.005",
        "Sensor faults: 5 cm noise, 5 % dropout, beam 19 (ground at 19 m) dead, 0.5 % crosstalk",
    ),
    ("weather_fog_bushes", "fog-bushes", "Dense fog and dense bushes (fog-bushes)"),
)


SEED = 2024
"""Root seed of every before/after figure's weather."""

HISTOGRAM_BINS_M = np.concatenate([np.arange(0, 10, 0.25), np.arange(10, 101, 2.0)])
"""Range bins of the returns-per-source panels: 0.25 m below 10 m, then 2 m."""

CROSSOVER_VISIBILITIES_M = (300.0, 100.0, 50.0, 25.0)
CROSSOVER_SIGNALS = (1.0, 0.3, 0.1)


def _source_counts(image: RangeImage) -> dict[str, int]:
    """Returns per source name (NONE excluded), in :data:`COLOURS` order."""
    return {
        s.name: int(np.count_nonzero(image.source == s))
        for s in COLOURS
        if np.any(image.source == s)
    }


def _histograms(image: RangeImage) -> dict[str, list[int]]:
    return {
        s.name: np.histogram(image.range_m[image.source == s], HISTOGRAM_BINS_M)[0].tolist()
        for s in COLOURS
        if np.any(image.source == s)
    }


def before_after_numbers(before: RangeImage, after: RangeImage, spec_text: str) -> dict:
    """What a before/after figure shows: returns per source and their range histograms."""
    hit = before.source != int(Source.NONE)
    return {
        "spec": spec_text,
        "seed": SEED,
        "returns_before": _source_counts(before),
        "returns_after": _source_counts(after),
        "histogram_bins_m": HISTOGRAM_BINS_M.tolist(),
        "histogram_before_all": np.histogram(before.range_m[hit], HISTOGRAM_BINS_M)[0].tolist(),
        "histogram_after": _histograms(after),
    }


def crossover_numbers() -> dict:
    """What the crossover figure shows: per visibility, extinction, fog margin, crossovers.

    For the figures' sensor (the synthetic scene's calibration) and hard targets of
    signal (reflectivity x backscatter) :data:`CROSSOVER_SIGNALS`.
    """
    sensor = highway_scene().image.calibration
    out = {}
    for visibility in CROSSOVER_VISIBILITIES_M:
        params = FogParams(visibility_m=visibility)
        out[f"{visibility:g}"] = {
            "extinction_per_m": float(params.extinction_per_m),
            "median_fog_margin": float(median_fog_margin(params, sensor)),
            "crossover_m": {
                f"{i:g}": float(crossover_range_m(i, params, sensor)) for i in CROSSOVER_SIGNALS
            },
        }
    return out


def _birds_eye(
    ax, image: RangeImage, counts: dict, title: str, volumes=None, world_to_sensor=None
) -> None:
    cloud = image.to_points()
    for source, colour in COLOURS.items():
        pick = cloud.source == source
        if pick.any():
            xy = cloud.xyz_m[pick]
            size = 0.6 if source in (Source.GROUND,) else 1.5
            ax.scatter(
                xy[:, 0],
                xy[:, 1],
                s=size,
                c=colour,
                linewidths=0,
                label=f"{source.name} ({counts[source.name]})",
            )
    if volumes is not None:
        _draw_volumes(ax, volumes, world_to_sensor)
    ax.plot(0, 0, marker="^", color="k", markersize=6)
    ax.set(
        xlim=(-30, 50), ylim=(-25, 25), aspect="equal", xlabel="x (m)", ylabel="y (m)", title=title
    )
    ax.legend(loc="lower left", fontsize=7, markerscale=6, framealpha=0.85)


def _draw_volumes(ax, volumes, world_to_sensor) -> None:
    """Vegetation outlines (world frame shifted into the sensor frame)."""
    from matplotlib.patches import Ellipse, Rectangle

    shift = world_to_sensor[:2, 3]
    for center, half, yaw, box in zip(
        volumes.center_m, volumes.half_size_m, volumes.yaw_rad, volumes.is_box, strict=True
    ):
        xy = center[:2] + shift
        if box:
            # Rectangle rotates about its anchor, the corner at local (-hx, -hy).
            c, s = math.cos(yaw), math.sin(yaw)
            corner = xy - np.array([c * half[0] - s * half[1], s * half[0] + c * half[1]])
            patch = Rectangle(
                corner,
                2 * half[0],
                2 * half[1],
                angle=math.degrees(yaw),
                fill=False,
                lw=0.6,
                ec="#2e9e3a",
            )
        else:
            patch = Ellipse(
                xy,
                2 * half[0],
                2 * half[1],
                angle=math.degrees(yaw),
                fill=False,
                lw=0.6,
                ec="#2e9e3a",
            )
        ax.add_patch(patch)


def _range_histogram(ax, numbers: dict) -> None:
    bins = np.asarray(numbers["histogram_bins_m"])
    ax.stairs(
        numbers["histogram_before_all"], bins, color="0.5", lw=1.2, label="all returns before"
    )
    for source, colour in COLOURS.items():
        if source.name in numbers["histogram_after"]:
            ax.stairs(
                numbers["histogram_after"][source.name],
                bins,
                color=colour,
                lw=1.2,
                label=f"{source.name} after",
            )
    ax.set(
        xscale="symlog",
        xlim=(0, 100),
        yscale="log",
        xlabel="range (m)",
        ylabel="returns per bin",
        title="returns per source against range",
    )
    ax.set_xticks([0, 1, 2, 5, 10, 20, 50, 100], ["0", "1", "2", "5", "10", "20", "50", "100"])
    ax.legend(fontsize=7)


def before_after(path: Path, spec_text: str, title: str, scene, context) -> tuple[Path, dict]:
    """One figure: bird's-eye before, after, and returns per source against range.

    Returns the image's path and the numbers it shows (:func:`before_after_numbers`).
    """
    plt = pyplot()
    result = apply_weather(scene.image, spec_text, np.random.SeedSequence(SEED), context)
    numbers = before_after_numbers(scene.image, result.image, spec_text)
    fig, axes = plt.subplots(1, 3, figsize=(19, 5.6), gridspec_kw={"width_ratios": [1, 1, 0.8]})
    spec = parse_spec(spec_text)
    volumes = context.vegetation if spec.vegetation is not None else None
    _birds_eye(axes[0], scene.image, numbers["returns_before"], "before (clear)")
    _birds_eye(
        axes[1], result.image, numbers["returns_after"], "after", volumes, scene.world_to_sensor
    )
    _range_histogram(axes[2], numbers)
    fig.suptitle(f"{title}\nspec: {spec_text}")
    return save_figure(fig, path), numbers


def fog_crossover(path: Path) -> tuple[Path, dict]:
    """Margins of hard targets and of the fog return against range, per visibility.

    Returns the image's path and the numbers it marks (:func:`crossover_numbers`).
    """
    plt = pyplot()
    numbers = crossover_numbers()
    sensor = highway_scene().image.calibration
    r = np.linspace(1.0, 120.0, 600)
    fig, axes = plt.subplots(1, 4, figsize=(19, 4.6), sharey=True)
    for ax, visibility in zip(axes, CROSSOVER_VISIBILITIES_M, strict=True):
        marks = numbers[f"{visibility:g}"]
        alpha = marks["extinction_per_m"]
        styles = ("-", "--", ":")
        for signal, style in zip(CROSSOVER_SIGNALS, styles, strict=True):
            margin = sensor.margin(signal / (r * r)) * np.exp(-2 * alpha * r)
            ax.plot(r, margin, "k" + style, lw=1, label=f"hard target, signal {signal}")
            cross = marks["crossover_m"][f"{signal:g}"]
            if cross < r[-1]:
                ax.axvline(cross, color="#e0790b", ls=style, lw=0.8)
        q_fog = marks["median_fog_margin"]
        ax.axhline(q_fog, color="#e0790b", lw=2, label="median fog return")
        ax.axhline(1.0, color="r", lw=1, label="detected half the time")
        ax.set(
            xscale="log",
            yscale="log",
            ylim=(1e-2, 1e5),
            xlabel="target range (m)",
            title=f"visibility {visibility:g} m: alpha {alpha:.4f} /m, fog {q_fog:.2f}",
        )
    axes[0].set_ylabel("margin (received power / threshold)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(
        "Fog: hard-target margin falls as exp(-2 alpha R) / R^2; beyond the crossover "
        "(orange verticals) the fog return is stronger"
    )
    return save_figure(fig, path), numbers


def figure_scene():
    """The sweep, the bushes and the context every before/after figure uses."""
    scene = highway_scene()
    volumes = place_volumes(
        scene.road, parse_spec("vegetation-dense").vegetation, np.random.default_rng(7)
    )
    context = WeatherContext(
        world_to_sensor=scene.world_to_sensor, vegetation=volumes, vehicles=scene.vehicles
    )
    return scene, context


def figure_numbers() -> dict[str, dict]:
    """The numbers of every figure, by file stem, computed without drawing."""
    scene, context = figure_scene()
    out = {}
    for stem, spec, _ in FIGURES:
        result = apply_weather(scene.image, spec, np.random.SeedSequence(SEED), context)
        out[stem] = before_after_numbers(scene.image, result.image, spec)
    out["weather_fog_crossover"] = crossover_numbers()
    return out


def write_numbers(path: Path, numbers: dict) -> Path:
    """``<stem>.json`` beside a figure: the numbers it was drawn from (to 12 digits)."""
    return write_json_atomic(path.with_suffix(".json"), significant(numbers))


def write_figures(out_dir: Path) -> list[Path]:
    """Write every figure and its numbers into ``out_dir``; returns the image paths."""
    scene, context = figure_scene()
    drawn = [
        before_after(out_dir / f"{stem}.png", spec, title, scene, context)
        for stem, spec, title in FIGURES
    ]
    drawn.append(fog_crossover(out_dir / "weather_fog_crossover.png"))
    for path, numbers in drawn:
        write_numbers(path, numbers)
    return [path for path, _ in drawn]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path("docs/figures"),
        help="directory for the PNG and JSON files (default: docs/figures)",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    for path in write_figures(args.output):
        log.info("wrote %s (numbers in %s)", path, path.with_suffix(".json").name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
