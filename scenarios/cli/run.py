"""``adathresh run``: closed-loop episodes of a scenario, phantom and missed brakes per filter."""

from __future__ import annotations

import sys

from scenarios.cli.common import (
    RESUMABLE_OUTPUT,
    count,
    output_option,
    progress,
    resume_option,
    seeds,
    warn,
)

NAME = "run"
HELP = "closed-loop episodes: the filtered detections drive the ego; brakes per 1000 km"


EPISODE_OPTIONS = ("scenario", "param", "filter", "seeds", "rig", "weather", "detector",
                   "duration_s", "speed_mps", "lanes", "vehicles", "stack", "confirm",
                   "reference")  # fmt: skip
"""The options that choose episodes: ``--from`` takes them all from a manifest instead."""


def add_arguments(p) -> None:
    from scenarios.cli.scenarios import catalog_option
    from sim.lidar import RIGS
    from sim.traffic import SCENARIO_NAMES, TrafficConfig

    p.add_argument(
        "--from",
        dest="manifest",
        metavar="MANIFEST",
        help="run the episodes of a run, sweep or matrix directory again (its manifest.json or "
        "the directory), bit for bit; takes every episode option from it",
    )
    p.add_argument(
        "--scenario",
        default="highway-traffic",
        metavar="ID|NAME",
        help="a catalogue id (`adathresh scenarios`) or a bare traffic situation "
        f"({', '.join(SCENARIO_NAMES)}); the options below override its fields",
    )
    catalog_option(p)
    p.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="situation parameter, e.g. distance_m=60 (repeatable)",
    )
    p.add_argument(
        "--filter",
        action="append",
        metavar="paper|single:X|PARAMS.json|oracle",
        help="threshold filter; repeat it to compare filters on the same episodes "
        "(without it: paper)",
    )
    p.add_argument(
        "--seeds", type=seeds, metavar="0-9", help="episode seeds (default: the scenario's, or 0)"
    )
    p.add_argument(
        "--rig",
        metavar="NAME",
        help=f"sensor rig: {', '.join(RIGS)} (default: the scenario's, or car_1x32)",
    )
    p.add_argument(
        "--weather",
        metavar="SPEC",
        help="weather spec or preset (default: the scenario's, or clear)",
    )
    p.add_argument(
        "--detector",
        default="mock",
        metavar="mock|DETECTOR.json|DIR",
        help="the calibrated mock detector, a detector configuration, or a directory of "
        "KITTI result files",
    )
    p.add_argument(
        "--duration-s",
        type=float,
        help="simulated seconds per episode (default: the scenario's, or 20)",
    )
    p.add_argument(
        "--speed-mps",
        type=float,
        help="the ego's start and desired speed (default: the scenario's, or "
        f"{TrafficConfig.ego_speed_mps:g}), held to what the weather allows "
        "(`adathresh weather --check SPEC` prints it)",
    )
    p.add_argument(
        "--lanes",
        type=count,
        help="lanes in the driving direction (default: the scenario's, or "
        f"{TrafficConfig.lanes_count})",
    )
    p.add_argument(
        "--vehicles",
        type=int,
        help="other vehicles of highway-traffic (default: the scenario's, or "
        f"{TrafficConfig.vehicles_count})",
    )
    p.add_argument(
        "--stack",
        default="production",
        choices=("production", "raw"),
        help="the stack after the filter: production (Kalman tracks confirmed 3 of 6, ACC at "
        "comfort, staged AEB) or raw (every kept detection acts at once) (default: production)",
    )
    p.add_argument(
        "--confirm",
        metavar="N/M",
        help="track confirmation: N hits within M frames (default: the stack's, 3/6 or 1/1)",
    )
    p.add_argument(
        "--reference",
        metavar="FILTER",
        help="compare every other filter with this one, paired by seed (default: the first "
        "--filter)",
    )
    p.add_argument(
        "--details",
        action="store_true",
        help="also write each episode's detections and events (details/) for `adathresh report`",
    )
    p.add_argument(
        "--frames-out",
        action="store_true",
        help="also write each episode's frames as a KITTI dataset with the detector's "
        "scored boxes (frames/<episode>/; not for the oracle, which senses nothing)",
    )
    p.add_argument("--workers", type=count, default=1, help="worker processes")
    resume_option(p, "run")
    output_option(p, "dir", "OUTDIR", help=RESUMABLE_OUTPUT)
    # what --from compares the episode options with: the parser's own defaults
    p.set_defaults(episode_defaults={name: p.get_default(name) for name in EPISODE_OPTIONS})


def scenario_entry(args, catalog):
    """The ``--scenario`` entry with the explicitly given options put over its fields."""
    from sim.traffic import parse_params

    entry = catalog.resolve(args.scenario)
    changes = {}
    if args.param:
        changes["params"] = {
            **dict(entry.params),
            **dict(parse_params(entry.situation, args.param)),
        }
    for option, field in (("rig", "rig"), ("weather", "weather"), ("duration_s", "duration_s"),
                          ("seeds", "seeds")):  # fmt: skip
        if getattr(args, option) is not None:
            changes[field] = getattr(args, option)
    traffic = {
        field: getattr(args, option)
        for option, field in (
            ("speed_mps", "ego_speed_mps"),
            ("lanes", "lanes_count"),
            ("vehicles", "vehicles_count"),
        )  # fmt: skip
        if getattr(args, option) is not None
    }
    if traffic:
        changes["traffic"] = traffic
    return entry.with_changes(**changes)


def run(args) -> int:
    from scenarios.closed_loop import run_to_directory
    from scenarios.pipeline import held_speeds
    from scenarios.summary import format_summary

    specs, reference = _from_manifest(args) if args.manifest else _episodes(args)
    for line in held_speeds(specs):
        warn(args, line)
    records, groups, comparisons = run_to_directory(
        specs,
        args.output,
        "run",
        args.workers,
        progress(args, "running", "episodes"),
        args.command_line,
        details=args.details,
        frames=args.frames_out,
        reference=reference,
        resume=getattr(args, "resume", False),
    )
    print(format_summary(groups, comparisons))
    failed = [r for r in records if not r.ran]
    for r in failed:
        print(f"episode {r.filter} seed {r.seed} failed: {r.error}", file=sys.stderr)
    print(f"wrote {len(records)} records -> {args.output}/records.jsonl")
    return 1 if failed and len(failed) == len(records) else 0


def _episodes(args):
    """The episodes the options choose, every filter with the oracle beside it."""
    from dataclasses import replace

    from adathresh.types import InputError
    from scenarios.cli.scenarios import load
    from scenarios.pipeline import ORACLE, Pipeline
    from sim.control import stack_preset

    tracker = None
    if args.confirm is not None:
        hits, _, window = args.confirm.partition("/")
        try:
            tracker = replace(stack_preset(args.stack).tracker, confirm_hits=int(hits),
                              confirm_window=int(window or hits))  # fmt: skip
        except ValueError:
            raise InputError(f"--confirm: expected N/M such as 3/6, got {args.confirm!r}") from None
    entry = scenario_entry(args, load(args))
    chosen = args.filter or ["paper"]
    reference = args.reference or chosen[0]
    if reference not in chosen:
        raise InputError(f"--reference: {reference!r} is not one of the --filter values")
    # every summary has the oracle-driven floor on the same seeds
    filters = chosen if ORACLE in chosen else [*chosen, ORACLE]
    specs = entry.specs(filters, detector=args.detector, tracker=tracker, stack=args.stack)
    # Build every stage once before anything runs: a bad name is an error now.
    for f in filters:
        Pipeline(specs[filters.index(f) * len(entry.seeds)])
    return specs, reference


def _from_manifest(args):
    """The episodes and reference filter a manifest records (``--from``)."""
    from adathresh.types import InputError
    from scenarios.closed_loop import episodes_from_manifest
    from scenarios.manifest import provenance_differences, read_manifest

    typed = [
        "--" + name.replace("_", "-")
        for name, default in args.episode_defaults.items()
        if getattr(args, name) != default
    ]
    if typed:
        raise InputError(
            f"--from takes every episode option from the manifest; drop {', '.join(typed)}"
        )
    manifest = read_manifest(args.manifest)
    for line in provenance_differences(manifest):
        warn(args, f"not the installation that wrote {args.manifest}, results may differ: {line}")
    return episodes_from_manifest(manifest)
