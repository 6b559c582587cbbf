"""Sweeps: dimensions, sampling, filters, conditions, Pareto fronts, resuming a killed sweep."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from adathresh.params import resolve_params
from adathresh.thresholds import PAPER, BinnedThreshold, QuadraticThreshold
from adathresh.types import InputError
from scenarios.catalog import load_catalog
from scenarios.records import EpisodeRecord, read_records, records_without_wall, run_key
from scenarios.sweep import (
    Dimension,
    condition_entry,
    filter_model,
    fronts,
    pareto_front,
    plan_sweep,
    unit_points,
)
from tests.scenarios.helpers import one_line_error, run
from weather import parse_spec


@pytest.fixture(scope="module")
def catalog():
    return load_catalog([])


# -------------------------------------------------------------- dimensions
def test_dimensions_map_the_unit_interval_linearly_or_logarithmically():
    fog = Dimension.parse("fog.visibility_m=25:400:log")
    assert (fog.low, fog.high, fog.log) == (25, 400, True)
    assert fog.at(0.0) == 25 and fog.at(1.0) == 400
    assert fog.at(0.5) == 100  # the geometric mean, sqrt(25 * 400)
    assert fog.at(0.25) == 50
    gamma = Dimension.parse("gamma=0.5:0.7")
    assert gamma.at(0.5) == 0.6 and gamma.at(1 / 3) == 0.5667  # four significant figures
    assert gamma.unit(gamma.at(0.3)) == pytest.approx(0.3)
    assert fog.unit(fog.at(0.8)) == pytest.approx(0.8, abs=1e-4)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("gamma=0.5", "expected NAME=LOW:HIGH"),
        ("gamma=0.5:0.7:lin", "expected NAME=LOW:HIGH"),
        ("=0.5:0.7", "expected NAME=LOW:HIGH"),
        ("gamma=a:0.7", "must be numbers"),
        ("gamma=0.7:0.5", "low 0.7 exceeds high 0.5"),
        ("fog.visibility_m=0:100:log", "needs low > 0"),
        ("gamma=nan:0.7", "must be finite"),
    ],
)
def test_bad_dimensions_are_named(text, match):
    with pytest.raises(InputError, match=match):
        Dimension.parse(text)


def test_grid_sobol_and_lhs_cover_the_cube_as_designed():
    rng = np.random.default_rng(0)
    grid = unit_points("grid", 2, 3, rng)
    assert grid.shape == (9, 2) and {tuple(p) for p in grid} == {
        (a, b) for a in (0, 0.5, 1) for b in (0, 0.5, 1)
    }
    assert unit_points("grid", 3, 1, rng).tolist() == [[0.5, 0.5, 0.5]]
    for method in ("sobol", "lhs"):
        points = unit_points(method, 3, 16, rng)
        assert points.shape == (16, 3) and ((points >= 0) & (points < 1)).all()
        # one point in each sixteenth of every axis (Sobol' in base 2, Latin hypercube)
        for axis in points.T:
            assert sorted(np.floor(axis * 16).astype(int)) == list(range(16))
    with pytest.raises(InputError, match="power of two, got 12"):
        unit_points("sobol", 2, 12, rng)
    with pytest.raises(InputError, match="unknown 'random'"):
        unit_points("random", 2, 4, rng)


# --------------------------------------------------------- filter settings
def test_filter_settings_keep_the_paper_where_not_swept():
    model = filter_model({"gamma": 0.65, "k": 0.5})
    assert model == QuadraticThreshold(PAPER.alpha, PAPER.beta, 0.65, PAPER.delta_m, 0.5)
    binned = filter_model({"bin2": 0.33})
    assert isinstance(binned, BinnedThreshold)
    centres = np.array([5, 15, 25, 35, 45, 55, 130.0])
    expected = np.round(PAPER(centres), 4)
    expected[2] = 0.33
    np.testing.assert_array_equal(binned.values, expected)
    assert binned(np.array([150.0]))[0] == 0.6  # beyond 60 m: the paper's plateau k
    assert filter_model({"threshold": 0.4})(np.array([3.0, 80.0])).tolist() == [0.4, 0.4]
    for values, match in (({"alpha": 0.1, "bin1": 0.3}, "mix filter families"),
                          ({"bin9": 0.3}, "bin0 to bin6"),
                          ({"gamma": 1.2}, "curve|gamma|threshold")):  # fmt: skip
        with pytest.raises(InputError, match=match):
            filter_model(values)


def test_a_plan_crosses_filters_conditions_scenarios_and_seeds(catalog):
    entries = [catalog.get("stopped-car-car"), catalog.get("fog-50m-stopped-car-car")]
    sweep = plan_sweep(
        entries,
        [Dimension.parse("gamma=0.5:1.1")],  # 1.1 puts the curve above 1 at d = 0: skipped
        "grid",
        3,
        ["paper", "single:0.5"],
        [Dimension.parse("fog.visibility_m=25:100:log"),
         Dimension.parse("situation.distance_m=50:70")],
        "grid",
        2,
        seeds=[0, 1],
    )  # fmt: skip
    labels = [label for label, _ in sweep.filters]
    assert labels == ["paper", "single:0.5", "gamma=0.5", "gamma=0.8"]
    assert len(sweep.skipped) == 1 and sweep.skipped[0].startswith("gamma=1.1:")
    assert len(sweep.specs) == 4 * 4 * 2 * 2  # filters x conditions x scenarios x seeds
    assert len({run_key(s) for s in sweep.specs}) == len(sweep.specs)
    swept = dict(sweep.filters)["gamma=0.8"]
    assert resolve_params(swept) == QuadraticThreshold(PAPER.alpha, PAPER.beta, 0.8)
    first = sweep.specs[0]
    assert first.scenario == "stopped-car-car[situation.distance_m=50]"
    assert parse_spec(first.weather).fog.visibility_m == 25
    assert dict(first.situation_params) == {"distance_m": 50.0}


def test_conditions_change_one_parameter_and_are_validated(catalog):
    clear = catalog.get("stopped-car-car")
    fogged = condition_entry(clear, {"fog.visibility_m": 40.0, "traffic.vehicles_count": 7.4})
    assert parse_spec(fogged.weather).fog.visibility_m == 40 and fogged.situation == "stopped-car"
    assert dict(fogged.traffic)["vehicles_count"] == 7  # an integer field gets an integer
    dense = condition_entry(catalog.get("vegetation-empty-road-car"),
                            {"vegetation.density_per_100m": 20.0})  # fmt: skip
    vegetation = parse_spec(dense.weather).vegetation
    assert (vegetation.density_per_100m, vegetation.lad_m2_m3) == (20, 3)  # lad kept
    for values, match in (({"fog.visibilty_m": 40.0}, "fog has no parameter 'visibilty_m'"),
                          ({"humidity": 0.5}, "expected a weather parameter"),
                          ({"situation.distance_m": -1.0}, "stopped-car.distance_m: -1 is outside"),
                          ({"fog.visibility_m": -1.0}, "visibility_m")):  # fmt: skip
        with pytest.raises(InputError, match=match):
            condition_entry(clear, values)


# ------------------------------------------------------------------ fronts
def test_the_pareto_front_is_the_set_no_other_point_dominates():
    costs = np.array([[0, 1], [1, 0], [1, 1], [0.5, 0.5], [np.nan, 0], [0.5, 0.5], [0, 2]])
    assert pareto_front(costs).tolist() == [True, True, False, True, False, True, False]
    assert pareto_front(np.zeros((1, 2))).tolist() == [True]


def _record(filter_, phantom, missed, oracle, km, weather="clear", seed=0):
    return EpisodeRecord(
        "s", weather, "car_1x32", filter_, seed, "v", distance_km=km, duration_s=20.0, frames=200,
        hard_brakes=0, phantom_brakes=phantom, missed_brakes=missed, oracle_brakes=oracle,
        emergency_brakes=0, collisions=0,
    )  # fmt: skip


def test_fronts_pool_seeds_per_weather_and_mark_the_undominated():
    records = [
        _record("a", 2, 0, 1, 0.5), _record("a", 0, 0, 1, 0.5, seed=1),   # 2 / 1 km, 0
        _record("b", 0, 1, 1, 0.5), _record("b", 0, 0, 1, 0.5, seed=1),   # 0, 1 / 1 km
        _record("c", 3, 1, 2, 1.0),                                        # dominated by a, b
        _record("c", 0, 0, 0, 1.0, weather="fog"),
        _record("d", 0, 0, 0, 1.0, weather="fog", seed=1).__class__(
            "s", "fog", "car_1x32", "d", 0, "v", error="boom"),
    ]  # fmt: skip
    clear, fog = fronts(records, {"a": "A"})
    assert (clear.weather, fog.weather) == ("clear", "fog")
    by = {p.filter: p for p in clear.points}
    assert by["a"].label == "A" and by["a"].phantom.count == 2 and by["a"].distance_km == 1.0
    assert by["a"].phantom.rate == pytest.approx(2000.0)  # per 1000 km
    assert by["b"].missed.rate == pytest.approx(1000.0)
    assert (by["b"].missed_fraction.k, by["b"].missed_fraction.n) == (1, 2)
    assert [by[f].pareto for f in "abc"] == [True, True, False]
    fog_by = {p.filter: p for p in fog.points}
    assert fog_by["c"].pareto and not fog_by["d"].pareto and fog_by["d"].errors == 1
    json.dumps([g.to_dict() for g in (clear, fog)], allow_nan=False)


# ---------------------------------------------------------- command line
SWEEP = ["sweep", "--scenario", "empty-road", "--param", "threshold=0.2:0.6", "--samples", "5",
         "--seeds", "0-1", "--duration-s", "3", "-q"]  # fmt: skip


def _adathresh(*argv):
    code = "import sys; from scenarios.cli import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, *map(str, argv)]


def test_a_killed_sweep_resumes_with_no_run_lost_or_repeated(tmp_path, capsys):
    """Kill a sweep outright mid-way (and tear its last line), resume it, compare to a whole run."""
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_adathresh(*SWEEP, "-o", killed), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    records = killed / "records.jsonl"
    deadline = time.monotonic() + 600  # a loaded machine starts the workers slowly
    while time.monotonic() < deadline and proc.poll() is None:
        if records.exists() and records.read_text().count("\n") >= 3:
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = records.read_text().splitlines()
    assert 3 <= len(before) < 10, "the sweep must be killed part-way"
    with open(records, "a") as f:
        f.write('{"scenario": "empty-road", "weather": "cle')  # a write cut short by the kill

    code, out, err = run(capsys, *SWEEP, "--resume", "-o", killed)
    assert code == 0, err
    after = read_records(records)
    assert len(after) == 10 and len({run_key(r) for r in after}) == 10  # 0 lost, 0 duplicated
    assert records.read_text().splitlines()[: len(before)] == before  # kept, not run again
    assert (killed / "sweep.json").exists() and "front" in out

    whole = tmp_path / "whole"
    assert run(capsys, *SWEEP, "-o", whole)[0] == 0
    uninterrupted = read_records(whole / "records.jsonl")
    assert records_without_wall(after) == records_without_wall(uninterrupted)


def test_resume_refuses_another_sweep_or_another_code_version(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s"
    small = ["sweep", "--scenario", "empty-road", "--param", "threshold=0.3:0.5", "--duration-s",
             "0.5", "-q"]  # fmt: skip
    assert run(capsys, *small, "--samples", "2", "-o", out)[0] == 0
    one_line_error(capsys, *small, "--samples", "3", "--resume", "-o", out,
                   match="holds another sweep")  # fmt: skip
    small += ["--samples", "2"]
    import scenarios.manifest

    monkeypatch.setattr(scenarios.manifest, "code_version",
                        lambda: {"package": "9.9", "git": None, "dirty": None})  # fmt: skip
    one_line_error(capsys, *small, "--resume", "-o", out, match="records of two code versions")
    one_line_error(capsys, *small, "--resume", "-o", tmp_path / "none", match="no such manifest")


def test_sweep_bad_input_is_one_line(tmp_path, capsys):
    base = ["sweep", "--scenario", "empty-road", "-o", tmp_path / "o"]
    for extra, match in (
        (["--param", "gama=0.5:0.7"], "mix filter families or are unknown"),
        (["--param", "gamma=0.5"], "expected NAME=LOW:HIGH"),
        (["--param", "gamma=0.5:0.7", "--method", "sobol", "--samples", "6"], "power of two"),
        (["--filter", "singel:0.5"], "neither a preset"),
        ([], "give filter dimensions (--param) or filters (--filter)"),
        (["--filter", "paper", "--vary", "fog.visibilty_m=20:40"], "fog has no parameter"),
        (["--filter", "paper", "--backend", "local", "--address", "auto"], "only with --backend"),
    ):
        one_line_error(capsys, *base, *extra, match=match)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_sweep_on_ray_equals_the_local_sweep(tmp_path, capsys):
    pytest.importorskip("ray")
    argv = ["sweep", "--scenario", "stopped-car-car", "--param", "threshold=0.3:0.6", "--samples",
            "2", "--vary", "rain.rate_mm_h=5:40:log", "--vary-samples", "2", "--duration-s",
            "3", "--seeds", "0", "--workers", "2", "-q"]  # fmt: skip
    assert run(capsys, *argv, "-o", tmp_path / "local")[0] == 0
    code, _, err = run(capsys, *argv, "--backend", "ray", "-o", tmp_path / "ray")
    assert code == 0, err
    local = read_records(tmp_path / "local" / "records.jsonl")
    assert len(local) == 4 and all(r.ran for r in local)
    assert records_without_wall(read_records(tmp_path / "ray" / "records.jsonl")) == (
        records_without_wall(local)
    )
    fronts_ = json.loads((tmp_path / "ray" / "sweep.json").read_text())["fronts"]
    assert {f["weather"] for f in fronts_} == {"rain:rate_mm_h=5", "rain:rate_mm_h=40"}
    assert all(math.isfinite(p["distance_km"]) for f in fronts_ for p in f["points"])


def test_a_sweep_on_ray_without_ray_writes_nothing(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a)
    )
    out = tmp_path / "o"
    one_line_error(capsys, *SWEEP, "--backend", "ray", "-o", out, match="adathresh[ray]")
    assert not out.exists()  # before: a manifest and an empty records.jsonl
