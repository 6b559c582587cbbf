"""``make docs``: the figures and the README tables that come from the code.

    python -m scenarios.docs            # or: make docs
    python -m benchmarks.timings        # or: make docs-timings (reruns the benchmarks, ~6 min)

writes ``docs/figures/*.png`` with the numbers each is drawn from beside it
(``*.json``, see :mod:`scenarios.weather_figures`), records the replay of the
real KITTI frames (``docs/fidelity.json``, :mod:`scenarios.fidelity`; when
``../shared/data/kitti_real`` is there) and rewrites the README's generated
blocks, which look like::

    <!-- generated: NAME (make docs) -->
    ...
    <!-- end: NAME -->

Each block's text is :data:`BLOCKS` ``[NAME]()``. ``tests/scenarios/test_docs.py``
recomputes the figures' numbers and the blocks and fails when a committed
figure or table no longer matches the code, so the docs cannot go stale
silently. Timings cannot be recomputed in a test; the README quotes them
only from the record ``docs/timings.json`` that :mod:`benchmarks.timings`
writes (with the commit and the machine), never by hand; the benchmarks
import the project, not the reverse, so ``make docs`` works from an installed
package too.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FIGURES = ROOT / "docs" / "figures"
TIMINGS = ROOT / "docs" / "timings.json"
DETECTOR = ROOT / "docs" / "detector.json"
"""The detector's acceptance tables (``make docs-detector`` writes them, minutes of simulation)."""
CLOSED_LOOP = ROOT / "docs" / "closed_loop.json"
"""The closed loop's acceptance tables (``make docs-closed-loop`` writes them, about an hour)."""
FIDELITY = ROOT / "docs" / "fidelity.json"
"""The record of ``python -m scenarios.fidelity`` on the real KITTI frames (README "Fidelity")."""
KITTI_REAL = ROOT.parent / "shared" / "data" / "kitti_real"

_BLOCK = re.compile(
    r"(<!-- generated: (?P<name>[\w-]+) \(make docs\) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)",
    re.S,
)


def threshold_table() -> str:
    """The paper preset's threshold at 0, 10, ..., 60 m and beyond delta."""
    from adathresh.thresholds import PAPER

    d = np.arange(0.0, PAPER.delta_m + 1, 10.0)
    header = ["d [m]", *(f"{x:g}" for x in d), f"> {PAPER.delta_m:g}"]
    values = ["thr(d)", *(f"{t:.3f}" for t in PAPER(d)), f"{PAPER.plateau:g}"]
    widths = [max(len(h), len(v)) for h, v in zip(header, values, strict=True)]

    def row(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([row(header), rule, row(values)]) + "\n"


def _duration(value_s: float) -> str:
    if value_s >= 1:
        return f"{value_s:.3g} s"
    if value_s >= 1e-3:
        return f"{value_s * 1e3:.3g} ms"
    return f"{value_s * 1e6:.3g} us"


def timings_table() -> str:
    """The recorded benchmark timings (:data:`TIMINGS`), with the run they come from."""
    import json

    if not TIMINGS.is_file():
        return "No timings recorded yet: run `make docs-timings`.\n"
    record = json.loads(TIMINGS.read_text())
    m, version = record["machine"], record["code_version"]
    rows = [
        f"| {r['name']} | {_duration(r['value'])} | {r['ratio']:.3g} x {r['reference']} |"
        for r in record["results"]
        if r.get("unit", "s") == "s" and "budget_s" not in r
    ]
    commit = (version["git"] or "?")[:12] + (" with local changes" if version["dirty"] else "")
    sort_ms = m["numpy_sort_1e6_s"] * 1e3
    return (
        "\n".join(
            [
                f"Measured {record['created'][:10]} at git {commit} on {m['processor']} "
                f"({m['cpus']} CPUs, numpy sort of 1e6 floats {sort_ms:.3g} ms):",
                "",
                "| benchmark | time | ratio to the reference measured in the same run |",
                "|---|---|---|",
                *rows,
                *_loop_rows(record["results"]),
            ]
        )
        + "\n"
    )


def _loop_rows(results: list[dict]) -> list[str]:
    """The closed-loop frames of ``benchmarks/bench_loop.py`` against their budgets, and km/h."""
    frames = [r for r in results if "stage_median_ms" in r]
    if not frames:
        return []
    rows = [
        "",
        "Closed-loop frames (busy highway, paper filter, every stage; median [10-90 %] per frame):",
        "",
        "| rig, weather | frame | budget | real time x | largest stages (ms) |",
        "|---|---|---|---|---|",
    ]
    for r in frames:
        stages = sorted(r["stage_median_ms"].items(), key=lambda kv: -kv[1])[:4]
        rows.append(
            f"| {r['name'].removeprefix('loop_frame_')} | {_duration(r['value'])} "
            f"[{_duration(r['p10_s'])}-{_duration(r['p90_s'])}] | {_duration(r['budget_s'])} | "
            f"{r['real_time_factor']:.3g} | {', '.join(f'{k} {v:.2g}' for k, v in stages)} |"
        )
    for r in results:
        if "km_per_hour" in r:
            rates, at_80 = r["km_per_hour"], r.get("km_per_hour_at_80kmh")
            rows += [
                "",
                f"Throughput (clear car episodes): {rates['1']:.0f} km/h with 1 worker, "
                f"{rates['2']:.0f} km/h with 2 ({r['speedup']:.2f}x)"
                + (
                    f"; the ego averaged {r['mean_speed_kmh']:.0f} km/h, so in km of 80 km/h "
                    f"driving: {at_80['1']:.0f} and {at_80['2']:.0f} km/h."
                    if at_80
                    else "."
                )
                + (
                    f" In the steady state (the episodes' own wall times, without the workers' "
                    f"start): {r['steady_km_per_hour']['1']:.0f} and "
                    f"{r['steady_km_per_hour']['2']:.0f} km/h ({r['steady_speedup']:.2f}x)."
                    if "steady_km_per_hour" in r
                    else ""
                ),
            ]
    starts = {r["name"]: r for r in results if r["name"].startswith("startup_")}
    if starts:
        help_, loop = starts["startup_help"], starts["startup_closed_loop"]
        rows += [
            "",
            f"Start-up (fresh processes, caches warm; median [min-max]): `adathresh --help` "
            f"{_duration(help_['value'])} [{_duration(help_['min_s'])}-{_duration(help_['max_s'])}]"
            f" (budget {_duration(help_['budget_s'])}; a bare interpreter "
            f"{_duration(help_['reference_value'])}); a closed-loop run to the end of its first "
            f"frame {_duration(loop['value'])} [{_duration(loop['min_s'])}-"
            f"{_duration(loop['max_s'])}] (budget {_duration(loop['budget_s'])}): imports "
            f"{_duration(loop['imports_s'])}, first frame {_duration(loop['first_frame_s'])}.",
        ]
    return rows


def fidelity_tables() -> str:
    """The KITTI replay comparison recorded in :data:`FIDELITY` (``make docs`` writes it)."""
    import json

    from scenarios.fidelity import format_tables

    if not FIDELITY.is_file():
        return "No comparison recorded yet: run `make docs` beside the KITTI frames.\n"
    return format_tables(json.loads(FIDELITY.read_text()))


def detector_tables() -> str:
    """The mock detector's Table 1 and clutter tables recorded in :data:`DETECTOR`."""
    import json

    from scenarios.detector_tables import (
        format_clutter,
        format_kitti_real,
        format_pattern,
        format_table1,
    )

    if not DETECTOR.is_file():
        return "No detector tables recorded yet: run `make docs-detector`.\n"
    record = json.loads(DETECTOR.read_text())
    version = record["code_version"]
    commit = (version["git"] or "?")[:12] + (" with local changes" if version["dirty"] else "")
    seeds = record["holdout_seeds"]
    head = (
        f"Recorded at git {commit}. Table 1, recall / precision of Car as KITTI's devkit counts "
        f"them at moderate difficulty (3D IoU 0.7), KITTI's front camera view, "
        f"{record['traffic']} traffic, held-out seeds {seeds[0]}-{seeds[-1]} x "
        f"{record['frames_per_run']} frames per rig:\n\n"
    )
    pattern = (
        "\nThe paper's per-distance pattern on the same frames: per 10 m bin, the labelled "
        "cars and the Car detections scoring at least 0.3 / 0.5 / 0.7 (every box, "
        "duplicates and clutter included):\n\n"
    )
    frames = next(iter(record["clutter"].values()))[0]["frames"]
    clutter = (
        "\nClutter: false positives per frame on the fleet's car and bus rigs, one seed x "
        f"{frames} frames of busy highway per scenario:\n\n"
    )
    return (
        head + format_table1(record) + pattern + format_pattern(record) + clutter
        + format_clutter(record) + "\n"
        + format_kitti_real(record)
    )  # fmt: skip


def closed_loop_tables() -> str:
    """The closed loop's tables recorded in :data:`CLOSED_LOOP`."""
    import json

    from scenarios.closed_loop_tables import format_tables

    if not CLOSED_LOOP.is_file():
        return "No closed-loop tables recorded yet: run `make docs-closed-loop`.\n"
    return format_tables(json.loads(CLOSED_LOOP.read_text()))


def ego_limits_table() -> str:
    """The ego types' longitudinal limits (:data:`sim.control.EGO_LIMITS`, sources there)."""
    from scenarios.formatting import table
    from scenarios.pipeline import RIG_EGO_TYPE
    from sim.control import EGO_LIMITS

    header = ["ego", "forward [m/s^2]", "comfort brake", "hard brake", "maximum brake",
              "jerk [m/s^3]", "brake build-up [m/s^3]", "dead time [s]", "rigs"]  # fmt: skip
    rows = [
        [
            name,
            f"{e.max_accel_mps2:g}",
            f"{e.comfort_decel_mps2:g}",
            f"{e.hard_brake_decel_mps2:g}",
            f"{e.max_decel_mps2:g}",
            f"{e.jerk_mps3:g}",
            f"{e.brake_jerk_mps3:g}",
            f"{e.delay_s:g}",
            ", ".join(r for r, kind in RIG_EGO_TYPE.items() if kind == name),
        ]  # fmt: skip
        for name, e in EGO_LIMITS.items()
    ]
    return table(header, rows) + "\n"


BLOCKS: dict[str, Callable[[], str]] = {
    "ego-limits": ego_limits_table,
    "threshold-table": threshold_table,
    "timings": timings_table,
    "fidelity": fidelity_tables,
    "detector": detector_tables,
    "closed-loop": closed_loop_tables,
}
"""README block name -> the function whose output it is."""


def readme_blocks(text: str) -> dict[str, str]:
    """The generated blocks of a README text, by name."""
    return {m["name"]: m["body"] for m in _BLOCK.finditer(text)}


def render_readme(text: str) -> str:
    """``text`` with every generated block replaced by what the code produces now.

    Raises
    ------
    KeyError
        For a block whose name is not in :data:`BLOCKS`.
    """

    def fill(match: re.Match) -> str:
        return match[1] + BLOCKS[match["name"]]() + match[4]

    return _BLOCK.sub(fill, text)


def main(argv: list[str] | None = None) -> int:
    from scenarios.weather_figures import write_figures

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--figures", type=Path, default=FIGURES, help=f"figure directory (default: {FIGURES})"
    )
    parser.add_argument("--readme", type=Path, default=README, help=f"default: {README}")
    parser.add_argument(
        "--kitti",
        type=Path,
        default=KITTI_REAL,
        help=f"the real KITTI frames the fidelity record compares with (default: {KITTI_REAL})",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    for path in write_figures(args.figures):
        log.info("wrote %s and its numbers", path)
    if (args.kitti / "label_2").is_dir():
        from adathresh.atomic import write_json_atomic
        from scenarios.fidelity import replay_and_measure
        from scenarios.formatting import significant

        log.info("replaying %s (about half a minute)", args.kitti)
        write_json_atomic(FIDELITY, significant(replay_and_measure(args.kitti)))
        log.info("wrote %s", FIDELITY)
    else:
        log.warning("%s: no KITTI frames, the fidelity record stays as it is", args.kitti)
    text = args.readme.read_text()
    updated = render_readme(text)
    if updated != text:
        args.readme.write_text(updated)
    log.info("%s: %s", args.readme, "updated" if updated != text else "up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
