"""What a new user hits (issue 12): every answer is right or says why not, no traceback, no junk."""

import argparse
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from adathresh.fit import Objective
from adathresh.params import save_model
from adathresh.thresholds import PAPER
from scenarios.cli import COMMANDS, build_parser
from tests.scenarios.helpers import one_line_error, run

README = Path(__file__).resolve().parents[2] / "README.md"


# ------------------------------------------------------------- silent wrong answers
def test_an_unreachable_recall_target_is_said_and_ranked_by_the_constraint(
    dataset, tmp_path, capsys
):
    det, gt = dataset / "det", dataset / "label_2"
    # every detection kept: the recall no threshold can exceed (same matching as fit)
    code, out, _ = run(capsys, "eval", "--gt", gt, "--det", det, "--classes", "Car", "--json")
    assert code == 0
    params = tmp_path / "p.json"
    fit = ["fit", "--det", det, "--gt", gt, "--objective", "precision@recall=0.99"]
    code, out, err = run(capsys, *fit, "-o", params)
    assert code == 0
    warning = re.search(r"recall target 0.99 is unreachable: .* the recall is (0\.\d+)", err)
    assert warning, err
    provenance = json.loads(params.read_text())["provenance"]["fit"]
    assert float(warning[1]) == pytest.approx(provenance["reachable_recall"], abs=5e-4)
    assert provenance["fit"]["constraint_met"] is False
    # The fit keeps more recall than the paper preset, so it ranks above it even though the
    # preset's raw precision is higher.
    fit_rates, paper_rates = provenance["fit"], provenance["paper"]
    assert fit_rates["recall"] > paper_rates["recall"]
    assert provenance["fit_beats_paper"] and "the fit ranks above the paper preset" in out
    # --strict: exit 2, nothing written
    strict = tmp_path / "strict.json"
    one_line_error(capsys, *fit, "--strict", "-o", strict, match="unreachable")
    assert not strict.exists()


def test_objective_ranking_puts_the_constraint_first():
    o = Objective.parse("precision@recall=0.8")
    assert o.rank(0.81, 0.5) > o.rank(0.79, 0.99)  # meets beats misses, whatever the precision
    assert o.rank(0.79, 0.1) > o.rank(0.60, 0.99)  # among misses: closer to the target
    assert o.rank(0.90, 0.7) > o.rank(0.85, 0.6)  # among meets: precision
    assert Objective("tradeoff").rank(0.8, 0.78) > Objective("tradeoff").rank(0.8, 0.7)


def test_a_quadratic_outside_the_unit_interval_is_refused(dataset, tmp_path, capsys):
    bad = tmp_path / "gamma.json"
    bad.write_text(
        json.dumps(
            {
                "schema_version": 1,
                "model": {"type": "quadratic", "alpha": 0, "beta": 0, "gamma": 1.4},
            }
        )
    )
    err = one_line_error(
        capsys,
        "apply",
        "--det",
        dataset / "det",
        "--params",
        bad,
        "-o",
        tmp_path / "o",
        match="model.curve",
    )
    assert "1.4 at d = 0 m" in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("bins", ["0,10,5", "=-5,10", "10", "0,10,10"])
@pytest.mark.parametrize("command", ["eval", "fit", "curve"])
def test_bad_distance_bins_are_errors(dataset, tmp_path, capsys, command, bins):
    argv = {
        "eval": ["eval", "--gt", dataset / "label_2", "--det", dataset / "det"],
        "fit": ["fit", "--det", dataset / "det", "-o", tmp_path / "p.json"],
        "curve": ["curve", "--params", "paper", "-o", tmp_path / "c.png"],
    }[command]
    option = f"--bins{bins}" if bins.startswith("=") else ["--bins", bins]
    one_line_error(capsys, *argv, *([option] if isinstance(option, str) else option), match="bins")


def test_density_refuses_a_folder_that_is_not_a_replay(kitti_real, tmp_path, capsys):
    fake = tmp_path / "fake"
    shutil.copytree(kitti_real / "velodyne", fake / "velodyne")
    one_line_error(capsys, "density", "--kitti", kitti_real, "--sim", fake, match="not a replay")
    shutil.copytree(kitti_real / "label_2", fake / "label_2")
    first = sorted((fake / "label_2").iterdir())
    first[0].write_text(first[1].read_text())  # another frame's objects
    err = one_line_error(
        capsys, "density", "--kitti", kitti_real, "--sim", fake, match="not a replay"
    )
    assert first[0].stem in err


def test_apply_refuses_params_fitted_in_another_distance_frame(dataset, tmp_path, capsys):
    det, calib = dataset / "det", dataset / "calib"
    lidar, camera = tmp_path / "lidar.json", tmp_path / "camera.json"
    assert run(capsys, "fit", "--det", det, "--calib", calib, "-o", lidar)[0] == 0
    assert run(capsys, "fit", "--det", det, "-o", camera)[0] == 0
    out = tmp_path / "o"
    one_line_error(capsys, "apply", "--det", det, "--params", lidar, "-o", out, match="--calib")
    one_line_error(
        capsys,
        "apply",
        "--det",
        det,
        "--params",
        camera,
        "--calib",
        calib,
        "-o",
        out,
        match="camera frame",
    )
    one_line_error(
        capsys,
        "apply",
        "--det",
        det,
        "--params",
        lidar,
        "--calib",
        calib,
        "--distance",
        "range",
        "-o",
        out,
        match="--distance horizontal",
    )
    one_line_error(
        capsys,
        "eval",
        "--gt",
        dataset / "label_2",
        "--det",
        det,
        "--params",
        lidar,
        match="--calib",
    )
    one_line_error(
        capsys,
        "curve",
        "--params",
        lidar,
        "--det",
        det,
        "-o",
        tmp_path / "c.png",
        match="--calib",
    )
    code, text, _ = run(
        capsys, "apply", "--det", det, "--params", lidar, "--calib", calib, "-o", out
    )
    assert code == 0 and "LiDAR frame" in text
    # files written before the structured record say it in words
    doc = json.loads(lidar.read_text())
    del doc["provenance"]["distances"]
    legacy = tmp_path / "legacy.json"
    legacy.write_text(json.dumps(doc))
    one_line_error(
        capsys, "apply", "--det", det, "--params", legacy, "-o", tmp_path / "o2", match="--calib"
    )
    # presets have no frame of their own
    assert run(capsys, "apply", "--det", det, "--params", "paper", "-o", tmp_path / "p")[0] == 0


def test_fit_measures_distances_as_asked(dataset, tmp_path, capsys):
    horizontal, ranged = tmp_path / "h.json", tmp_path / "r.json"
    det = dataset / "det"
    assert run(capsys, "fit", "--det", det, "-o", horizontal)[0] == 0
    assert run(capsys, "fit", "--det", det, "--distance", "range", "-o", ranged)[0] == 0
    bins = [json.loads(p.read_text())["provenance"]["fit"]["bins"] for p in (horizontal, ranged)]
    # a 3D range is never shorter than the horizontal distance of the same box
    d_h = np.array([b["distance_m"] for b in bins[0] if b["count"]])
    d_r = np.array([b["distance_m"] for b in bins[1] if b["count"]])
    assert np.all(d_r >= d_h - 0.2) and not np.allclose(d_r, d_h)
    assert json.loads(ranged.read_text())["provenance"]["distances"]["mode"] == "range"


def test_eval_says_which_classes_it_could_not_evaluate(dataset, tmp_path, capsys):
    gt, det = dataset / "label_2", dataset / "det"
    one_line_error(
        capsys, "eval", "--gt", gt, "--det", det, "--classes", "Truck", match="nothing to evaluate"
    )
    code, out, err = run(
        capsys, "eval", "--gt", gt, "--det", det, "--classes", "Car,Truck", "--json"
    )
    assert code == 0 and json.loads(out)["not_evaluated"] == ["Truck"]
    assert err.count("warning") == 1 and "Truck" in err


def test_unknown_class_names_are_warned_about_once(dataset, tmp_path, capsys):
    det = tmp_path / "det"
    shutil.copytree(dataset / "det", det)
    renamed = 0
    for path in sorted(det.iterdir())[:5]:
        lines = path.read_text().splitlines()
        renamed += sum(line.startswith("Car ") for line in lines)
        path.write_text("".join(re.sub(r"^Car ", "Kar ", ln) + "\n" for ln in lines))
    assert renamed > 0
    code, _, err = run(capsys, "eval", "--gt", dataset / "label_2", "--det", det)
    assert code == 0
    lines = [ln for ln in err.splitlines() if "unknown class" in ln]
    assert len(lines) == 1 and f"'Kar' ({renamed} objects)" in lines[0]


def test_weather_check_echoes_every_parameter(capsys):
    one_line_error(capsys, "weather", "--check", "", match="empty")
    one_line_error(capsys, "weather", "--check", "  ", match="empty")
    from dataclasses import fields

    from weather.vegetation import VegetationParams

    code, out, _ = run(capsys, "weather", "--check", "vegetation:lad=2.0")
    assert code == 0
    echoed = out.split("valid, as ", 1)[1].splitlines()[0].strip()
    assert echoed.startswith("vegetation:")
    names = [kv.split("=")[0] for kv in echoed.split(":", 1)[1].split(",")]
    assert names == [f.name for f in fields(VegetationParams)]
    code, out, _ = run(capsys, "weather", "--check", "clear")
    assert out.splitlines()[0] == "clear: valid, as clear"
    # then the speeds it allows (sim.odd): none binds a human in clear air, 50 m fog does
    assert out.splitlines()[1] == "speeds it allows: human drivers no limit"
    code, out, _ = run(capsys, "weather", "--check", "fog-50m")
    assert "human drivers 11.8 m/s" in out and "  car_1x32: 10.5 m/s" in out


def test_run_says_when_the_weather_holds_the_ego_below_the_speed_asked(tmp_path, capsys):
    argv = ["run", "--scenario", "empty-road", "--duration-s", "0.5", "--seeds", "0", "-q"]
    code, _, err = run(capsys, *argv, "--weather", "fog-50m", "-o", tmp_path / "fog")
    assert code == 0
    assert err.count("warning:") == 1  # one line for the filter and its oracle row
    assert "the ego's 25 m/s is held to 10.5 m/s in fog-50m on car_1x32" in err
    code, _, err = run(capsys, *argv, "--weather", "fog-50m", "--speed-mps", "9",
                       "-o", tmp_path / "slow")  # fmt: skip
    assert code == 0 and "held to" not in err
    code, _, err = run(capsys, *argv, "-o", tmp_path / "clear")
    assert code == 0 and "held to" not in err


# --------------------------------------------------------------- crashes and leftovers
def _commands_with_output(dataset, tmp_path, kitti_root):
    det = dataset / "det"
    return {
        "fit": ("file", ["fit", "--det", det]),
        "curve": ("file", ["curve", "--params", "paper"]),
        "apply": ("dir", ["apply", "--det", det, "--params", "paper"]),
        "kitti-demo": ("dir", ["kitti-demo", "--frames", "5"]),
        "scan": ("dir", ["scan", "--frames", "1"]),
        "replay-kitti": ("dir", ["replay-kitti", "--kitti", kitti_root]),
    }


def test_every_output_path_gets_the_same_checks(dataset, tmp_path, capsys):
    # The commands' -o goes through one check before any work: an existing directory
    # where a file goes, an existing output without --force, a file in the way.
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep").write_text("mine")
    afile = tmp_path / "afile"
    afile.write_text("x")
    for name, (kind, argv) in _commands_with_output(dataset, tmp_path, dataset).items():
        if kind == "file":
            one_line_error(capsys, *argv, "-o", taken, match="is a directory")
            one_line_error(capsys, *argv, "-o", afile, match="--force")
        else:
            one_line_error(capsys, *argv, "-o", taken, match="not empty")
        one_line_error(capsys, *argv, "-o", afile / "below", match="is not a directory")
        assert (taken / "keep").read_text() == "mine", name
    view = ["view", dataset, "-o", taken]
    one_line_error(capsys, *view, match="is a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "taken"]


def test_force_replaces_a_file_output(dataset, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text("old")
    assert run(capsys, "fit", "--det", dataset / "det", "-o", params, "--force")[0] == 0
    assert json.loads(params.read_text())["schema_version"] == 1


def test_readme_examples_write_under_out():
    text = README.read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    commands = [c for b in blocks for c in b.replace("\\\n", " ").splitlines()]
    outputs = [m for c in commands for m in re.findall(r"(?:-o|--output)\s+(\S+)", c)]
    assert len(outputs) >= 8
    assert all(o.startswith("out/") for o in outputs), outputs


def test_out_is_ignored_by_git():
    ignore = (README.parent / ".gitignore").read_text().splitlines()
    assert "out/" in ignore


# ------------------------------------------------------------------ help and progress
def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_command_is_listed_and_every_option_explained_with_its_default():
    choices = _subparsers()
    assert len(choices) == len(COMMANDS)
    for name, p in choices.items():
        text = p.format_help()
        for action in p._actions:
            if isinstance(action, argparse._HelpAction) or not action.option_strings:
                continue
            assert action.help, f"{name} {action.option_strings[0]}: no help"
            default = action.default
            if default is None or default is False or action.nargs == 0:
                continue
            shown = ",".join(default) if isinstance(default, list) else str(default)
            assert f"default: {shown}" in " ".join(text.split()), (name, action.dest)


def test_scan_help_lists_the_rigs_and_defaults_of_the_registries(capsys):
    from sim.lidar import RIGS
    from sim.traffic import SCENARIO_NAMES, TrafficConfig

    code, out, _ = run(capsys, "scan", "--help")
    flat = " ".join(out.split())
    assert code == 0 and ", ".join(RIGS) in flat and ", ".join(SCENARIO_NAMES) in flat
    assert f"lanes in the driving direction (default: {TrafficConfig.lanes_count})" in flat
    code, out, _ = run(capsys, "replay-kitti", "--help")
    from sim.lidar import SENSORS

    assert ", ".join(SENSORS) in " ".join(out.split())


def test_version(capsys):
    from scenarios.manifest import code_version

    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.startswith(f"adathresh {code_version()['package']}")


def test_top_level_help_does_not_build_every_command():
    # `adathresh --help` must stay instant: the commands' options (which read the
    # registries, and with them numpy) are only built for the command that runs.
    parser = build_parser([])
    assert all(len(p._actions) == 1 for p in _subparsers_of(parser).values())


def _subparsers_of(parser):
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_progress_lines_through_a_pipe_and_quiet(dataset, capsys, monkeypatch):
    import scenarios.progress

    monkeypatch.setattr(
        scenarios.progress.Progress.__init__,
        "__defaults__",
        ("items", True, None, 0.0, scenarios.progress.time.monotonic),
    )
    argv = ["eval", "--gt", dataset / "label_2", "--det", dataset / "det", "--classes", "Car"]
    code, _, err = run(capsys, *argv)
    assert code == 0
    assert re.search(r"reading labels: \d+/40 files \(\d+ %\), [\d.e+]+ files/s", err), err
    assert "(done in" in err
    code, _, err = run(capsys, *argv, "-q")
    assert code == 0 and err == ""


def test_curve_names_its_distances_and_keeps_the_legend_off_the_curves(dataset, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from adathresh.plots import pyplot, threshold_figure

    code, out, _ = run(
        capsys,
        "curve",
        "--params",
        "paper",
        "--det",
        dataset / "det",
        "--calib",
        dataset / "calib",
        "-o",
        tmp_path / "c.png",
    )
    assert code == 0 and "distances: LiDAR frame" in out
    fig = threshold_figure({"paper": PAPER, "other": PAPER}, distances="somewhere")
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    assert not legend.overlaps(ax.get_window_extent())
    assert "somewhere" in ax.get_xlabel()
    pyplot().close(fig)


def test_saved_models_round_trip_after_validation(tmp_path):
    # the validation of the curve does not reject what fit writes
    path = save_model(tmp_path / "p.json", PAPER)
    from adathresh.params import load_model

    assert load_model(path) == PAPER


@pytest.mark.parametrize(
    "argv, match",
    [
        (["scan", "--frames", "0"], "--frames: must be at least 1"),
        (["scan", "--frames", "2.5"], "--frames: expected a positive integer"),
        (["scan", "--seed", "-1"], "--seed: must be at least 0"),
        (["scan", "--lanes", "0"], "--lanes: must be at least 1"),
        (["scan", "--vehicles", "-3"], "vehicles_count"),
        (["kitti-demo", "--frames", "0"], "--frames"),
    ],
)
def test_bad_numbers_are_one_line_errors(tmp_path, capsys, argv, match):
    one_line_error(capsys, *argv, "-o", tmp_path / "x", match=match)
    assert not (tmp_path / "x").exists()


def test_bad_distances_are_one_line_errors(dataset, tmp_path, capsys):
    det = dataset / "det"
    one_line_error(
        capsys, "fit", "--det", det, "--delta-m", "nan", "-o", tmp_path / "p.json", match="delta_m"
    )
    one_line_error(
        capsys,
        "fit",
        "--det",
        det,
        "--switch-m",
        "nan",
        "-o",
        tmp_path / "p.json",
        match="switch_m",
    )


def test_a_figure_path_matplotlib_cannot_write_is_refused_before_any_work(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "curve.txt"
    one_line_error(capsys, "curve", "--params", "paper", "-o", out, match="suffixes")
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_an_output_in_a_place_nobody_can_write_is_a_user_error(tmp_path, capsys, dataset):
    # root passes the permission bits; /proc refuses anyway: exit 2, not a raw errno
    one_line_error(
        capsys, "apply", "--det", dataset / "det", "--params", "paper", "-o", "/proc/adathresh-x",
        match="cannot write in /proc",
    )  # fmt: skip


def test_unknown_classes_warn_in_every_command_that_takes_them(capsys, dataset, tmp_path):
    code, out, err = run(
        capsys, "fit", "--det", dataset / "det", "--classes", "Kar,Car", "-o", tmp_path / "p.json"
    )
    assert code == 0 and "unknown class name(s) 'Kar'" in err


# --------------------------------------------------------------------- matrix
@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--filter", "single:2"], "must lie in [0, 1]"),
        (["--filter", "nope.json"], "neither a preset"),
        (["--scenario", "fog-25m-highwya-car"], "did you mean fog-25m-highway-car"),
        (["--backend", "ray"], "ray"),
    ],
)
def test_matrix_rejects_a_bad_filter_or_scenario_before_any_output(tmp_path, capsys, argv, match):
    import importlib.util

    if argv[0] == "--backend" and importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed")
    one_line_error(capsys, "matrix", *argv, "-o", tmp_path / "m", match=match)
    assert not (tmp_path / "m").exists()


def test_matrix_writes_a_run_directory_that_report_reads_and_resume_finishes(tmp_path, capsys):
    from scenarios.manifest import read_manifest
    from scenarios.records import read_records, records_without_wall

    out = tmp_path / "m"
    argv = ["matrix", "--scenario", "cut-in-car", "--filter", "paper", "-q", "-o", out]
    code, text, err = run(capsys, *argv)
    assert code == 0, err
    assert "cut-in-car-paper: ok" in text
    manifest = read_manifest(out, "matrix")
    assert {e["filter"] for e in manifest["parameters"]["episodes"]} == {"paper", "oracle"}
    complete = read_records(out / "records.jsonl")
    assert len(complete) == 2 and json.loads((out / "matrix.json").read_text())["cases"]
    code, _, err = run(capsys, "report", out, "-o", tmp_path / "report.html")
    assert code == 0, err
    # a run killed after its first record: --resume runs the other only, none twice
    lines = (out / "records.jsonl").read_text().splitlines(keepends=True)
    (out / "records.jsonl").write_text(lines[0] + lines[1][:20])  # the second cut short
    code, text, err = run(capsys, *argv[:-2], "--resume", "-o", out)
    assert code == 0, err
    assert records_without_wall(read_records(out / "records.jsonl")) == records_without_wall(
        complete
    )


def test_run_resumes_an_interrupted_directory_with_no_episode_lost_or_repeated(tmp_path, capsys):
    from scenarios.records import read_records, records_without_wall

    out = tmp_path / "r"
    argv = ["run", "--scenario", "stopped-car", "--duration-s", "1", "--seeds", "0-1", "-q"]
    assert run(capsys, *argv, "-o", out)[0] == 0
    complete = read_records(out / "records.jsonl")
    assert len(complete) == 4  # two seeds, paper and the oracle
    lines = (out / "records.jsonl").read_text().splitlines(keepends=True)
    (out / "records.jsonl").write_text("".join(lines[:2]) + lines[2][:30])
    code, _, err = run(capsys, *argv, "--resume", "-o", out)
    assert code == 0, err
    resumed = (out / "records.jsonl").read_text().splitlines(keepends=True)
    assert resumed[:2] == lines[:2]  # kept, not run again
    assert records_without_wall(read_records(out / "records.jsonl")) == records_without_wall(
        complete
    )
    # another run's directory is not resumed into
    other = [a if a != "0-1" else "0" for a in argv]
    one_line_error(capsys, *other, "--resume", "-o", out, match="another run")


def test_run_from_a_manifest_reruns_a_run_or_a_matrix_bit_for_bit(tmp_path, capsys):
    from scenarios.records import read_records, records_without_wall

    first, again = tmp_path / "first", tmp_path / "again"
    argv = ["run", "--scenario", "cut-in", "--duration-s", "1", "--filter", "single:0.5",
            "--filter", "paper", "--seeds", "1", "-q"]  # fmt: skip
    assert run(capsys, *argv, "-o", first)[0] == 0
    code, text, err = run(capsys, "run", "--from", first / "manifest.json", "-q", "-o", again)
    assert code == 0, err
    assert records_without_wall(read_records(again / "records.jsonl")) == records_without_wall(
        read_records(first / "records.jsonl")
    )
    # the comparison against the reference filter comes back too
    summary = [json.loads((d / "summary.json").read_text()) for d in (first, again)]
    assert summary[0]["comparisons"] == summary[1]["comparisons"] != []
    one_line_error(capsys, "run", "--from", first, "--filter", "paper", "-o", tmp_path / "x",
                   match="drop --filter")  # fmt: skip
    matrix = tmp_path / "matrix"
    assert run(capsys, "matrix", "--scenario", "cut-in-car", "--filter", "paper", "-q",
               "-o", matrix)[0] == 0  # fmt: skip
    assert run(capsys, "run", "--from", matrix, "-q", "-o", tmp_path / "m2")[0] == 0
    assert records_without_wall(read_records(tmp_path / "m2" / "records.jsonl")) == (
        records_without_wall(read_records(matrix / "records.jsonl"))
    )


def test_rerun_reads_relative_paths_from_where_the_run_was_made(tmp_path, capsys, monkeypatch):
    from adathresh.params import resolve_params, save_model
    from scenarios.records import read_records, records_without_wall

    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir(), elsewhere.mkdir()
    save_model(work / "mine.json", resolve_params("single:0.4"))
    monkeypatch.chdir(work)
    argv = ["run", "--scenario", "cut-in-car", "--filter", "mine.json", "--duration-s", "1",
            "--seeds", "0", "-q", "-o", "first"]  # fmt: skip
    assert run(capsys, *argv)[0] == 0
    assert json.loads((work / "first" / "manifest.json").read_text())["cwd"] == str(work)
    monkeypatch.chdir(elsewhere)  # mine.json is not here: the run's directory is
    code, _, err = run(capsys, "rerun", work / "first", "-o", "again")
    assert code == 0, err
    assert f"(in {work})" in err
    assert records_without_wall(read_records(elsewhere / "again" / "records.jsonl")) == (
        records_without_wall(read_records(work / "first" / "records.jsonl"))
    )
    # a manifest written before the working directory was recorded reads, and runs from here
    manifest = json.loads((work / "first" / "manifest.json").read_text())
    del manifest["cwd"]
    (work / "first" / "manifest.json").write_text(json.dumps(manifest))
    code, _, err = run(capsys, "rerun", work / "first", "-o", "third")
    assert code == 2 and "'mine.json' is neither a preset" in err and "Traceback" not in err


def test_rerun_runs_the_recorded_command_again_into_a_new_directory(tmp_path, capsys):
    from scenarios.cli.rerun import with_output
    from scenarios.records import read_records, records_without_wall

    first, again = tmp_path / "first", tmp_path / "again"
    argv = ["sweep", "--scenario", "stopped-car-car", "--filter", "paper", "--duration-s", "1",
            "--vary", "rain.rate_mm_h=5:40:log", "--vary-samples", "2", "--seeds", "0",
            "-q"]  # fmt: skip
    assert run(capsys, *argv, "-o", first)[0] == 0
    recorded = json.loads((first / "manifest.json").read_text())["command_line"]
    assert recorded == [*argv, "-o", str(first)]  # the subcommand's words, not sys.argv
    code, _, err = run(capsys, "rerun", first, "-o", again)
    assert code == 0, err
    assert "adathresh sweep --scenario stopped-car-car" in err and str(again) in err
    assert records_without_wall(read_records(again / "records.jsonl")) == records_without_wall(
        read_records(first / "records.jsonl")
    )
    assert run(capsys, "rerun", first, "-o", again)[0] == 2  # exists: --force replaces it
    assert run(capsys, "rerun", first, "-o", again, "--force")[0] == 0
    assert with_output(["scan", "-ox", "--frames", "3", "--output=y", "--force"], "z") == [
        "scan", "--frames", "3", "-o", "z"
    ]  # fmt: skip
    assert with_output(["run", "--resume", "-o", "x"], "z") == ["run", "-o", "z"]
    (tmp_path / "empty").mkdir()
    manifest = json.loads((first / "manifest.json").read_text())
    (tmp_path / "empty" / "manifest.json").write_text(json.dumps({**manifest, "command_line": []}))
    one_line_error(capsys, "rerun", tmp_path / "empty", "-o", tmp_path / "x",
                   match="no adathresh command line")  # fmt: skip
