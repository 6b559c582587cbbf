"""The ``adathresh`` command line: one console script with subcommands.

Each subcommand imports what it needs when it runs, so ``adathresh --help``
stays instant. User errors (bad files, values, names) exit with status 2 and
one line on stderr; results go to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_BINS = "0,10,20,30,40,50,60"


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _names(text: str) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected at least one class name")
    return names


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text}")
    return value


def _plateau(text: str):
    return None if text == "continuous" else _fraction(text)


def _existing_dir(text: str) -> Path:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory")
    return path


def _progress(args, label):
    from scenarios.progress import ProgressBar

    return ProgressBar(label, enabled=not getattr(args, "quiet", False))


def _emit_json(doc) -> None:
    json.dump(doc, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


# --------------------------------------------------------------------- fit
def _describe_fit(name, f) -> str:
    from adathresh.fit import PaperFit

    if isinstance(f, PaperFit):
        m = f.model
        return (
            f"  {name}: alpha={m.alpha:.6g} beta={m.beta:.6g} gamma={m.gamma:.6g} "
            f"delta_m={m.delta_m:g} k={'continuous' if m.k is None else m.k} "
            f"(constrained: {f.constrained}, active bins: {int(f.active.sum())})"
        )
    what = f.objective.describe()
    return (
        f"  {name}: {what} {f.value:.4f} (recall {f.rates.recall:.3f}, precision "
        f"{f.rates.precision:.3f}); paper preset {f.paper_value:.4f} (recall "
        f"{f.paper_rates.recall:.3f}, precision {f.paper_rates.precision:.3f})"
    )


def cmd_fit(args) -> int:
    import numpy as np

    from adathresh.fit import Objective, PreselectRule, fit_paper, fit_to_ground_truth
    from adathresh.kitti.dataset import (
        distance_frame,
        load_detections,
        load_labelled_set,
        match_table,
    )
    from adathresh.params import save_model
    from adathresh.thresholds import PerClassThreshold
    from adathresh.types import InputError

    provenance = {
        "det": str(args.det),
        "classes": args.classes,
        "distance_frame": distance_frame(args.calib),
    }
    if args.objective == "paper":
        dets = load_detections(args.det, args.calib, _progress(args, "reading detections"))
        rule = PreselectRule(args.near, args.far, args.switch_m)
        title = "paper procedure fit"

        def fit_for(classes):
            scores, dists = dets.scores_and_distances(classes)
            return fit_paper(scores, dists, rule, args.bins, args.delta_m, args.k)
    else:
        if args.gt is None:
            raise InputError(f"--objective {args.objective} needs --gt (ground truth)")
        objective = Objective.parse(args.objective)
        data = load_labelled_set(args.gt, args.det, args.calib, _progress(args, "reading labels"))
        rng = np.random.default_rng(args.seed)
        provenance.update(gt=str(args.gt), seed=args.seed)
        title = f"ground-truth fit ({objective.describe()}, {args.family})"

        def fit_for(classes):
            table = match_table(data, classes, args.match, args.iou, exclusive=False)
            return fit_to_ground_truth(table, objective, args.family, rng, args.bins)

    overall = fit_for(args.classes)
    fits = {c: fit_for([c]) for c in args.classes} if args.per_class else {}
    provenance["fit"] = overall.to_dict()
    model = overall.model
    if fits:
        provenance["per_class"] = {c: f.to_dict() for c, f in fits.items()}
        model = PerClassThreshold({c: f.model for c, f in fits.items()}, overall.model)
    save_model(args.output, model, provenance)
    print(title)
    for name, f in ({", ".join(args.classes): overall} | fits).items():
        print(_describe_fit(name, f))
    print(f"distances: {distance_frame(args.calib)}")
    print(f"wrote {args.output}")
    return 0


# ------------------------------------------------------------------- apply
def cmd_apply(args) -> int:
    from adathresh.kitti.dataset import apply_directory
    from adathresh.params import resolve_params

    model = resolve_params(args.params)
    summary = apply_directory(
        args.det,
        model,
        args.output,
        args.calib,
        args.force,
        args.distance,
        _progress(args, "reading detections"),
    )
    print(
        f"kept {summary['n_kept']} of {summary['n_in']} detections in "
        f"{summary['n_frames']} frames -> {args.output}"
    )
    print(f"distances: {summary['distance_frame']}")
    return 0


# -------------------------------------------------------------------- eval
def cmd_eval(args) -> int:
    from adathresh.kitti.dataset import evaluate, load_labelled_set
    from adathresh.params import resolve_params
    from adathresh.thresholds import ConstantThreshold
    from scenarios.report import format_evaluation

    model = None
    if args.params is not None:
        model = resolve_params(args.params)
    elif args.threshold is not None:
        model = ConstantThreshold(args.threshold)
    data = load_labelled_set(args.gt, args.det, args.calib, _progress(args, "reading labels"))
    if model is not None:
        data = data.filtered(model, args.distance)
    result = evaluate(data, args.classes, args.match, args.iou, args.bins, args.distance)
    result["filter"] = args.params or (
        f"single:{args.threshold:g}" if args.threshold is not None else None
    )
    if args.json:
        _emit_json(result)
    else:
        print(format_evaluation(result))
    return 0


# ------------------------------------------------------------------- curve
def cmd_curve(args) -> int:
    from adathresh.fit import PreselectRule, bin_statistics
    from adathresh.kitti.dataset import load_detections
    from adathresh.params import resolve_params
    from adathresh.plots import plot_threshold_curves

    models = {spec: resolve_params(spec) for spec in args.params}
    stats = samples = None
    if args.det is not None:
        dets = load_detections(args.det, args.calib, _progress(args, "reading detections"))
        s, d = dets.scores_and_distances(args.classes)
        keep = PreselectRule().mask(s, d)
        stats = bin_statistics(s[keep], d[keep], args.bins)
        samples = (d, s)
    path = plot_threshold_curves(models, args.output, stats, samples)
    print(f"wrote {path}")
    return 0


# -------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from scenarios.kitti_demo import run_demo

    result = run_demo(
        args.output, n_frames=args.frames, seed=args.seed, progress=_progress(args, "evaluating")
    )
    print(result["table"])
    print(f"\n{result['note']}")
    for name, path in result["files"].items():
        print(f"{name}: {path}")
    return 0


# --------------------------------------------------------------- simulation
def _scenario_params(pairs: list[str]) -> tuple:
    from adathresh.types import InputError

    out = []
    for text in pairs or []:
        key, sep, value = text.partition("=")
        if not sep or not key:
            raise InputError(f"--param: expected KEY=VALUE, got {text!r}")
        try:
            out.append((key, float(value)))
        except ValueError:
            out.append((key, value))
    return tuple(out)


def cmd_scan(args) -> int:
    from scenarios.scan import ScanSpec, scan_dataset
    from sim.traffic import TrafficConfig

    spec = ScanSpec(
        scenario=args.scenario,
        scenario_params=_scenario_params(args.param),
        rig=args.rig,
        frames=args.frames,
        seed=args.seed,
        weather=args.weather,
        traffic=TrafficConfig(lanes_count=args.lanes, vehicles_count=args.vehicles),
    )
    summary = scan_dataset(spec, args.output, args.fov, args.force, _progress(args, "simulating"))
    sources = ", ".join(f"{k} {v}" for k, v in sorted(summary["sources"].items()))
    print(
        f"wrote {summary['frames']} frames, {summary['points']} points ({sources}), "
        f"{summary['labelled']} labels -> {args.output}"
    )
    return 0


def cmd_weather(args) -> int:
    from weather import PRESETS, describe_models, parse_spec

    if args.check is not None:
        print(f"{args.check}: valid, as {parse_spec(args.check)}")
        return 0
    print(describe_models())
    print("\npresets: " + ", ".join(PRESETS))
    return 0


def cmd_view(args) -> int:
    from scenarios.view import view_frame

    path = view_frame(args.dataset, args.frame, args.output, args.extent_m)
    print(f"wrote {path}")
    return 0


def cmd_replay_kitti(args) -> int:
    from scenarios.replay import replay_dataset

    summary = replay_dataset(
        args.kitti, args.sensor, args.output, args.seed, args.force, _progress(args, "replaying")
    )
    print(
        f"replayed {summary['frames']} frames with {args.sensor} "
        f"({summary['points']} points) -> {args.output}"
    )
    return 0


def cmd_density(args) -> int:
    from scenarios.replay import density_table, format_density

    rows = density_table(args.kitti, args.sim)
    if args.json:
        _emit_json({"objects": rows})
    else:
        print(format_density(rows))
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr (status 2), like every other user error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="adathresh",
        description="Density-aware adaptive confidence thresholds for LiDAR 3D detections: "
        "fit, apply and evaluate them, and stress them in simulation.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name, func, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(func=func)
        p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
        return p

    def distances(p):
        p.add_argument(
            "--calib",
            type=_existing_dir,
            metavar="DIR",
            help="KITTI calib directory: distances in the LiDAR frame (default: camera "
            "frame, sqrt(x^2 + z^2))",
        )
        p.add_argument(
            "--distance",
            choices=("horizontal", "range"),
            default="horizontal",
            help="horizontal distance (the paper's d, default) or 3D range",
        )

    def matching(p):
        p.add_argument(
            "--match",
            choices=("3d", "bev", "center"),
            default="3d",
            help="how detections match ground truth for rates (default 3d IoU)",
        )
        p.add_argument(
            "--iou",
            type=_fraction,
            metavar="X",
            help="IoU a match needs (default: KITTI per class, Car 0.7, Ped/Cyc 0.5)",
        )

    p = add("fit", cmd_fit, "fit threshold parameters to detections (and ground truth)")
    p.add_argument(
        "--det",
        type=_existing_dir,
        required=True,
        metavar="DIR",
        help="detections, KITTI label files with scores",
    )
    p.add_argument("--gt", type=_existing_dir, metavar="DIR", help="ground-truth label_2 files")
    p.add_argument(
        "--objective",
        default="paper",
        help="paper (the paper's procedure, default), tradeoff, f1 or "
        "precision@recall=R (these need --gt)",
    )
    p.add_argument(
        "--family",
        choices=("quadratic", "binned"),
        default="quadratic",
        help="model fitted to the ground truth (default quadratic)",
    )
    p.add_argument(
        "--classes",
        type=_names,
        default=["Car"],
        metavar="A,B",
        help="classes to fit on (default Car)",
    )
    p.add_argument(
        "--per-class", action="store_true", help="one model per class, the joint fit as default"
    )
    p.add_argument(
        "--bins",
        type=_floats,
        default=_floats(DEFAULT_BINS),
        metavar="EDGES",
        help=f"distance bin edges in m (default {DEFAULT_BINS})",
    )
    p.add_argument("--near", type=_fraction, default=0.5, help="pre-selection below --switch-m")
    p.add_argument("--far", type=_fraction, default=0.3, help="pre-selection from --switch-m on")
    p.add_argument("--switch-m", type=float, default=40.0, help="pre-selection switch distance")
    p.add_argument("--delta-m", type=float, help="end of the quadratic (default: last bin edge)")
    p.add_argument(
        "--k",
        type=_plateau,
        default=None,
        metavar="K|continuous",
        help="plateau beyond delta (default continuous)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the ground-truth optimiser")
    distances(p)
    matching(p)
    p.add_argument("-o", "--output", required=True, metavar="PARAMS.json")

    p = add("apply", cmd_apply, "filter detection files with a threshold")
    p.add_argument("--det", type=_existing_dir, required=True, metavar="DIR")
    p.add_argument("--params", required=True, metavar="FILE|paper|single:X")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR")
    p.add_argument("--force", action="store_true", help="replace a non-empty OUTDIR")
    distances(p)

    p = add("eval", cmd_eval, "KITTI AP and recall/precision/trade-off of detections")
    p.add_argument("--gt", type=_existing_dir, required=True, metavar="DIR")
    p.add_argument("--det", type=_existing_dir, required=True, metavar="DIR")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--params", metavar="FILE|paper|single:X", help="filter first")
    group.add_argument(
        "--threshold", type=_fraction, metavar="X", help="filter with a single threshold first"
    )
    p.add_argument(
        "--classes",
        type=_names,
        default=["Car", "Pedestrian", "Cyclist"],
        metavar="A,B",
        help="classes to evaluate (default Car,Pedestrian,Cyclist)",
    )
    p.add_argument("--bins", type=_floats, default=_floats(DEFAULT_BINS), metavar="EDGES")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    distances(p)
    matching(p)

    p = add("curve", cmd_curve, "plot threshold curves (the paper's Figure 3 view)")
    p.add_argument(
        "--params",
        action="append",
        required=True,
        metavar="FILE|paper|single:X",
        help="a model to draw (repeatable)",
    )
    p.add_argument(
        "--det",
        type=_existing_dir,
        metavar="DIR",
        help="detections whose per-bin score statistics are drawn",
    )
    p.add_argument("--classes", type=_names, default=["Car"], metavar="A,B")
    p.add_argument("--bins", type=_floats, default=_floats(DEFAULT_BINS), metavar="EDGES")
    p.add_argument("--calib", type=_existing_dir, metavar="DIR")
    p.add_argument("-o", "--output", required=True, metavar="CURVE.png")

    p = add("scan", cmd_scan, "simulate traffic and LiDAR and write a KITTI-format dataset")
    from_traffic = "empty-road, highway-traffic, stopped-car, slow-lead, cut-in"
    p.add_argument("--scenario", default="highway-traffic", help=f"one of {from_traffic}")
    p.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="scenario parameter, e.g. distance_m=60 (repeatable)",
    )
    p.add_argument("--rig", default="car_1x32", help="car_1x32 (default), van_4x32, bus_6x32")
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--weather",
        default="clear",
        metavar="SPEC",
        help="weather spec, e.g. fog:visibility_m=50 (default clear)",
    )
    p.add_argument(
        "--fov",
        choices=("front", "360"),
        default="front",
        help="label objects in the front camera's view (KITTI's rule) or all around",
    )
    p.add_argument("--lanes", type=int, default=3)
    p.add_argument("--vehicles", type=int, default=20, help="other vehicles (random traffic)")
    p.add_argument("--force", action="store_true", help="replace a non-empty OUTDIR")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR")

    p = add("weather", cmd_weather, "weather models: parameters, units, defaults, ranges")
    p.add_argument("--list", action="store_true", help="every model, its parameters and presets")
    p.add_argument("--check", metavar="SPEC", help="validate a spec, e.g. fog:visibility_m=50")

    p = add("view", cmd_view, "bird's-eye PNG of a frame: points by source, ground-truth boxes")
    p.add_argument("dataset", type=_existing_dir, metavar="DIR")
    p.add_argument("--frame", default="000000")
    p.add_argument("--extent-m", type=float, default=60.0, help="half width of the view")
    p.add_argument("-o", "--output", required=True, metavar="VIEW.png")

    p = add(
        "replay-kitti",
        cmd_replay_kitti,
        "rebuild labelled KITTI frames as synthetic scenes and raycast them",
    )
    p.add_argument(
        "--kitti",
        type=_existing_dir,
        required=True,
        metavar="DIR",
        help="KITTI root with label_2/ and calib/",
    )
    p.add_argument("--sensor", default="hdl64e", help="hdl64e (default), hdl32e, vlp32c")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR")

    p = add("density", cmd_density, "points per labelled object: real KITTI vs simulated")
    p.add_argument("--kitti", type=_existing_dir, required=True, metavar="DIR")
    p.add_argument("--sim", type=_existing_dir, required=True, metavar="DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = add("demo", cmd_demo, "the built-in default job: fit and compare thresholds end to end")
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR")
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from adathresh.types import InputError, MissingDependency

    try:
        return args.func(args)
    except (InputError, MissingDependency) as exc:
        print(f"adathresh {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"adathresh {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
