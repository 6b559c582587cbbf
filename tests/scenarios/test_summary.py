"""scenarios.records and scenarios.summary: the record schema both ways, pooling with exact
intervals, the oracle floor first, paired comparisons, and the printed tables."""

import json

import numpy as np
import pytest

from adathresh.types import InputError
from scenarios.records import EpisodeRecord
from scenarios.safety import episode_safety
from scenarios.stats import garwood
from scenarios.summary import aggregate, compare, format_summary, summary_json
from sim.control import EGO_LIMITS
from tests.scenarios.test_safety import braking, column, make_trace, sources

CAR = EGO_LIMITS["car"]
IDENTITY = {
    "scenario": "stopped-car",
    "weather": "fog:visibility=30",
    "rig": "car_1x32",
    "filter": "paper",
    "code_version": "abc123",
}


def record(trace, seed=0, **kw):
    return EpisodeRecord.from_safety(
        episode_safety(trace, CAR),
        **(IDENTITY | {"stack": "production"} | kw),
        seed=seed,
        fp_per_frame=0.25,
        recall=0.8,
        precision=0.9,
        wall_s=1.5,
        wall_stage_ms={"raycast": 1.2, "planner": 0.05},
    )


def fog_phantom(n=400):
    """A trace of 40 s (1 km) with one fog phantom brake at 10 s."""
    return braking(
        n, column(n, _100_105=-7.0), cause_id=column(n, -1, _95_105=4),
        cause_sources=sources(n, _95_105=("FOG",)),
    )  # fmt: skip


def test_record_is_one_json_line_with_every_key_and_round_trips():
    rec = record(fog_phantom())
    line = rec.to_json()
    assert "\n" not in line
    data = json.loads(line)
    new = {"stack", "stopped_s", "brake_events", "phantom_brake_causes", "missed_dangerous",
           "follower_collisions", "rear_end_conflicts", "min_follower_ttc_s"}  # fmt: skip
    assert new <= set(data)
    assert {k for k in data if "wall" in k} == {"wall_s", "wall_stage_ms"}
    assert data["phantom_brake_sources"] == {"FOG": 1}
    assert data["phantom_brake_causes"]["clutter"] == 1 and data["min_ttc_s"] is None
    assert EpisodeRecord.from_json(line) == rec


def test_a_failed_episode_records_its_error_and_seed():
    failed = EpisodeRecord(**IDENTITY, seed=7, error="RuntimeError: boom", wall_s=0.2)
    data = json.loads(failed.to_json())
    assert data["error"] == "RuntimeError: boom" and data["seed"] == 7
    assert data["phantom_brakes"] is None and not failed.ran and failed.stack == "production"
    assert EpisodeRecord.from_json(failed.to_json()) == failed


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"recall": 1.5}, "EpisodeRecord.recall"),
        ({"seed": -1}, "EpisodeRecord.seed"),
        ({"hard_brakes": 1.5}, "EpisodeRecord.hard_brakes"),
        ({"min_ttc_s": float("nan")}, "EpisodeRecord.min_ttc_s"),
        ({"phantom_brake_sources": {"FOG": -1}}, "phantom_brake_sources"),
        ({"phantom_brake_causes": {"ghost": 1}}, "phantom_brake_causes"),
        ({"stack": None}, "EpisodeRecord.stack"),
        ({"colisions": 0}, "unknown keys \\['colisions'\\]"),
    ],
)
def test_bad_records_name_the_field(change, message):
    data = json.loads(record(make_trace(10)).to_json()) | change
    with pytest.raises(InputError, match=message):
        EpisodeRecord.from_json(json.dumps(data))


def test_aggregation_pools_per_group_with_intervals_and_puts_the_oracle_first():
    n = 400  # 40 s, 1 km per episode
    quiet = make_trace(n)
    crash = braking(n, np.zeros(n), 0.0, oracle_command=column(n, _50_60=-5.0),
                    collision=column(n, False, _70_400=True))  # fmt: skip
    records = [
        record(fog_phantom(), seed=0),
        record(fog_phantom(), seed=1),
        record(quiet, seed=2),
        record(quiet, seed=0, filter="single:0.5"),
        record(crash, seed=1, filter="single:0.5"),
        EpisodeRecord(**(IDENTITY | {"filter": "single:0.5"}), seed=2, error="boom"),
        record(quiet, seed=0, filter="oracle"),
    ]
    oracle, paper, single = aggregate(records)
    assert (oracle.filter, paper.filter, single.filter) == ("oracle", "paper", "single:0.5")
    assert (paper.episodes, paper.errors, single.episodes, single.errors) == (3, 0, 3, 1)
    assert paper.distance_km == pytest.approx(3.0) and paper.duration_h == pytest.approx(120 / 3600)
    rate = paper.rate("clutter")
    assert rate.count == 2 and rate.rate == pytest.approx(2 / 0.003)
    assert (rate.low, rate.high) == pytest.approx(tuple(np.array(garwood(2)) / 0.003))
    assert paper.rates["phantom_brakes"].per_hour.high == pytest.approx(
        garwood(2)[1] / (120 / 3600)
    )
    assert paper.clutter_sources == (("FOG", 2),) and paper.rates["hard_brakes"].count == 2
    zero = single.rate("phantom_brakes")
    assert zero.count == 0 and zero.high == pytest.approx(3.689 / 0.002, rel=1e-3)
    assert single.missed_fraction.k == 1 and single.missed_fraction.n == 1
    assert single.rates["missed_dangerous"].count == 1  # it collided
    assert single.collision_episodes.k == 1 and single.collision_episodes.n == 2
    assert paper.recall == pytest.approx(0.8) and single.min_ttc_s is None


def test_the_tables_show_the_floor_causes_grades_and_the_exposure_needed():
    records = [record(fog_phantom(), seed=s) for s in range(4)]
    records += [record(make_trace(400), seed=s, filter="single:0.5") for s in range(4)]
    records += [record(make_trace(400), seed=s, filter="oracle") for s in range(4)]
    groups = aggregate(records)
    comparisons = compare(records, "single:0.5")
    text = format_summary(groups, comparisons)
    assert "clutter by source" in text and "FOG 4" in text
    assert "dangerous / harmless" in text
    assert "paired by seed" in text and "paper" in text.split("paired by seed")[1]
    assert "needs 2,996 km without one" in text and "no oracle-driven row" not in text
    # 4 against 0 in 4 seeds, one each: p = 2 / 16 by the exact permutation test
    (clutter,) = [c for c in comparisons if c.metric == "clutter"]
    assert clutter.filter == "paper" and clutter.result.p_value == pytest.approx(2 / 16)
    data = summary_json(groups, comparisons)
    json.dumps(data, allow_nan=False)  # the infinite ratio is written as "inf"
    assert data["comparisons"][0]["ratio"] == "inf"
    assert "no oracle-driven row" in format_summary(aggregate(records[:8]))


def test_the_matrix_runs_each_oracle_episode_once_however_many_filters_share_it():
    from scenarios.matrix import case_results, cases, matrix_specs
    from scenarios.records import run_key

    matrix = cases(filters=["paper", "single:0.5"])
    specs = matrix_specs(matrix)
    seeds = {c.entry.id: len(c.specs()) for c in matrix}
    # two filters and the oracle per scenario, each episode once
    assert len(specs) == 3 * sum(seeds.values())
    assert len({run_key(s) for s in specs}) == len(specs)
    assert sum(s.filter == "oracle" for s in specs) == sum(seeds.values())
    # each case gets its episodes and its scenario's oracle episodes, from one record each
    records = [record(make_trace(40), seed=s.seed, filter=s.filter, scenario=s.scenario,
                      weather=s.weather, rig=s.rig) for s in specs]  # fmt: skip
    results = case_results(matrix, records)
    assert [r.id for r in results] == [c.id for c in matrix]
    for case, result in zip(matrix, results, strict=True):
        n = seeds[case.entry.id]
        assert result.metrics["episodes"] == n and len(result.records) == 2 * n
        assert {r.filter for r in result.records} == {case.filter, "oracle"}
    # and the summary counts each oracle episode once
    oracle_rows = [g for g in aggregate(records) if g.filter == "oracle"]
    assert {g.scenario: g.episodes for g in oracle_rows} == seeds
