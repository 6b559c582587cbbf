"""End-to-end checks of the KITTI subcommands: fit, apply, eval, curve, demo."""

import json
import shutil

import pytest

from adathresh.params import load_model, model_from_dict
from tests.scenarios.helpers import one_line_error, run


def test_fit_apply_eval_round_trip(dataset, tmp_path, capsys):
    params = tmp_path / "p.json"
    code, out, _ = run(
        capsys, "fit", "--det", dataset / "det", "--calib", dataset / "calib", "-o", params
    )
    assert code == 0 and "paper procedure fit" in out and "LiDAR frame" in out
    assert load_model(params).delta_m == 60.0
    assert json.loads(params.read_text())["provenance"]["fit"]["method"] == "paper"

    code, out, _ = run(
        capsys,
        "apply",
        "--det",
        dataset / "det",
        "--params",
        params,
        "--calib",
        dataset / "calib",
        "-o",
        tmp_path / "filtered",
    )
    assert code == 0
    files = sorted((tmp_path / "filtered").glob("*.txt"))
    assert len(files) == 40
    from scenarios.manifest import read_manifest

    manifest = read_manifest(tmp_path / "filtered", "apply")  # how the files were filtered
    assert load_model(params) == model_from_dict(manifest["parameters"]["params"])
    assert manifest["parameters"]["distance"] == "horizontal"
    kept_lines = sum(len(f.read_text().splitlines()) for f in files)
    assert f"kept {kept_lines} of" in out
    # every kept line is an original line, byte for byte
    original = (dataset / "det" / files[0].name).read_text().splitlines()
    assert set(files[0].read_text().splitlines()) <= set(original)

    code, out, _ = run(
        capsys,
        "eval",
        "--gt",
        dataset / "label_2",
        "--det",
        dataset / "det",
        "--params",
        params,
        "--calib",
        dataset / "calib",
        "--json",
    )
    assert code == 0
    doc = json.loads(out)
    assert set(doc) >= {"classes", "overall", "by_distance", "matching"}
    car = doc["classes"]["Car"]
    assert set(car) == {"bbox", "bev", "3d", "aos"}
    assert set(car["3d"]) == {"R11", "R40"} and set(car["3d"]["R40"]) == {
        "easy",
        "moderate",
        "hard",
    }
    assert 0 <= car["3d"]["R40"]["moderate"] <= 100
    assert {"recall", "precision", "tradeoff", "n_gt", "n_det"} <= set(doc["overall"])
    assert doc["by_distance"][0]["bin_m"] == [0.0, 10.0]
    assert doc["overall"]["n_det"] == kept_lines  # all synthetic classes are evaluated
    assert doc["matching"]["mode"] == "3d"


def test_eval_threshold_and_text_output(dataset, capsys):
    code, out, _ = run(
        capsys,
        "eval",
        "--gt",
        dataset / "label_2",
        "--det",
        dataset / "det",
        "--threshold",
        "0.5",
        "--classes",
        "Car",
    )
    assert (
        code == 0
        and "overall, every labelled object counting: recall" in out
        and "camera frame" in out
    )


def test_ground_truth_fit_and_presets(dataset, tmp_path, capsys):
    params = tmp_path / "gt.json"
    code, out, _ = run(
        capsys,
        "fit",
        "--det",
        dataset / "det",
        "--gt",
        dataset / "label_2",
        "--objective",
        "tradeoff",
        "--per-class",
        "--classes",
        "Car,Pedestrian",
        "-o",
        params,
    )
    assert code == 0 and "paper preset" in out
    doc = json.loads(params.read_text())
    assert doc["model"]["type"] == "per_class" and set(doc["model"]["classes"]) == {
        "Car",
        "Pedestrian",
    }
    for preset in ("paper", "single:0.5"):
        code, _, _ = run(
            capsys,
            "apply",
            "--det",
            dataset / "det",
            "--params",
            preset,
            "-o",
            tmp_path / preset.replace(":", "_"),
        )
        assert code == 0


def test_curve(dataset, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, _, _ = run(
        capsys,
        "curve",
        "--params",
        "paper",
        "--params",
        "single:0.5",
        "--det",
        dataset / "det",
        "-o",
        tmp_path / "c.png",
    )
    assert code == 0 and (tmp_path / "c.png").stat().st_size > 1000


def test_user_errors_exit_2_with_one_line(dataset, tmp_path, capsys):
    one_line_error(
        capsys,
        "eval",
        "--gt",
        tmp_path / "nope",
        "--det",
        dataset / "det",
        match="no such directory",
    )
    partial = tmp_path / "partial"
    partial.mkdir()
    shutil.copy(dataset / "det" / "000000.txt", partial / "000000.txt")
    one_line_error(
        capsys, "eval", "--gt", dataset / "label_2", "--det", partial, match="frame ids differ"
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(
        capsys,
        "apply",
        "--det",
        empty,
        "--params",
        "paper",
        "-o",
        tmp_path / "o",
        match="no label files",
    )
    one_line_error(
        capsys,
        "apply",
        "--det",
        dataset / "det",
        "--params",
        "single:2",
        "-o",
        tmp_path / "o",
        match="[0, 1]",
    )
    one_line_error(
        capsys,
        "fit",
        "--det",
        dataset / "det",
        "--objective",
        "f1",
        "-o",
        tmp_path / "x.json",
        match="needs --gt",
    )


def test_apply_is_atomic_on_a_bad_file(dataset, tmp_path, capsys):
    bad = tmp_path / "det"
    shutil.copytree(dataset / "det", bad)
    path = bad / "000017.txt"
    lines = path.read_text().splitlines() or ["Car -1 -1 0 1 1 10 10 1.5 1.6 4 0 1.6 10 0 0.5"]
    lines[-1] = lines[-1].rsplit(" ", 1)[0] + " 1.7"
    path.write_text("\n".join(lines) + "\n")
    err = one_line_error(
        capsys,
        "apply",
        "--det",
        bad,
        "--params",
        "paper",
        "-o",
        tmp_path / "out",
        match="field score",
    )
    assert "000017.txt" in err
    assert not (tmp_path / "out").exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_apply_refuses_to_overwrite_without_force(dataset, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine\n")
    one_line_error(
        capsys, "apply", "--det", dataset / "det", "--params", "paper", "-o", out, match="--force"
    )
    assert (out / "keep.txt").exists()
    code, _, _ = run(
        capsys, "apply", "--det", dataset / "det", "--params", "paper", "-o", out, "--force"
    )
    assert code == 0 and not (out / "keep.txt").exists()


def test_demo_end_to_end(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, out, _ = run(capsys, "kitti-demo", "-o", tmp_path / "demo", "--frames", "40")
    assert code == 0
    for row in ("single 0.3", "single 0.5", "single 0.7", "adaptive, paper preset"):
        assert row in out
    results = json.loads((tmp_path / "demo" / "results.json").read_text())
    rows = {r["setting"]: r for r in results["rows"]}
    # Raising a single threshold trades recall for precision, monotonically.
    recalls = [rows[f"single {t}"]["recall"] for t in ("0.3", "0.5", "0.7")]
    precisions = [rows[f"single {t}"]["precision"] for t in ("0.3", "0.5", "0.7")]
    assert recalls == sorted(recalls, reverse=True) and precisions == sorted(precisions)
    assert (tmp_path / "demo" / "curve.png").exists()
    from scenarios.manifest import read_manifest

    manifest = read_manifest(tmp_path / "demo", "kitti-demo")
    assert manifest["parameters"] == {"frames": 40} and manifest["seeds"] == {"demo": 0}
