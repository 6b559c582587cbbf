"""The closed loop: episodes, records, determinism, parallel runs, the run command, the env."""

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from scenarios.catalog import load_catalog
from scenarios.closed_loop import run_episode, run_episodes
from scenarios.docs import README
from scenarios.pipeline import EpisodeSpec, Pipeline, domain_speeds
from scenarios.records import read_records, records_without_wall
from sim.lidar import rig_preset
from sim.streams import stream
from sim.traffic import TrafficConfig
from tests.scenarios.helpers import one_line_error, run
from weather.spec import parse_spec

SHORT = TrafficConfig(duration_s=4.0, vehicles_count=15)


def _spec(**kw):
    base = EpisodeSpec(duration_s=4.0, traffic=SHORT)
    return replace(base, **kw)


def _stopped_car(rig, distance_m, filter_, seed=0, speed=25.0):
    return EpisodeSpec(
        scenario="stopped-car",
        situation="stopped-car",
        situation_params=(("distance_m", distance_m),),
        rig=rig,
        filter=filter_,
        seed=seed,
        duration_s=14.0,
        traffic=TrafficConfig(ego_speed_mps=speed, duration_s=14.0),
    )


@pytest.mark.parametrize(
    ("rig", "distance_m", "speed"), [("car_1x32", 120.0, 25.0), ("bus_6x32", 120.0, 14.0)]
)
def test_the_oracle_stops_behind_a_stopped_car_at_comfort(rig, distance_m, speed):
    # 120 m (the car enters the sensors' reach at about 104 m): ACC's comfort braking
    # suffices, 25^2 / (2 * 4.05) = 77 m for the car, 14^2 / (2 * 1.5) = 65 m for the bus
    record = run_episode(_stopped_car(rig, distance_m, "oracle", speed=speed))
    assert record.error is None
    assert record.collisions == 0 and record.missed_brakes == 0 and record.phantom_brakes == 0
    assert record.min_ttc_s > 0.95  # nuPlan's TTC bound
    assert record.distance_km * 1000 < distance_m  # it stopped short of the car
    comfort = {"car_1x32": 4.05, "bus_6x32": 1.5}[rig]  # sim.control.EGO_LIMITS
    assert record.peak_decel_mps2 <= comfort + 1e-9 and record.brake_events == 0


def test_the_raw_stack_brakes_fully_at_first_sight_the_production_stack_does_not():
    # 60 m at 25 m/s needs 5.4 m/s^2: the raw stack's IDM brakes at up to 8 m/s^2 at
    # once and stops 1.3 s short; the production stack's ACC brakes at comfort, and its
    # AEB's partial stage takes over two frames later because stopping needs more (the
    # brake threat), and stops too, closer (min TTC 0.68 s; staged by TTC alone, it
    # came in at 1.6 s and hit the car)
    raw = run_episode(replace(_stopped_car("car_1x32", 60.0, "oracle"), stack="raw"))
    assert raw.collisions == 0 and raw.peak_decel_mps2 == pytest.approx(8.0)
    assert raw.emergency_brakes == 0  # IDM alone
    production = run_episode(_stopped_car("car_1x32", 60.0, "oracle"))
    assert production.collisions == 0 and production.emergency_brakes >= 1
    assert production.min_ttc_s < raw.min_ttc_s


def test_the_bus_stops_for_a_stopped_car_where_it_still_sees_it():
    # stopped-car-city-bus, seed 1: the paper filter confirms the car about 50 m short
    # at 14 m/s; before, ACC's comfort 1.5 m/s^2 and a TTC-staged AEB hit it at 7.7 m/s,
    # then, braking on the brake threat but stopping 2 m short, inside the front
    # sensors' blind zone, it crept into it at 0.8 m/s (44 of 45 seeds)
    spec = replace(_stopped_car("bus_6x32", 120.0, "paper", seed=1, speed=14.0))
    record = run_episode(spec)
    assert record.error is None and record.collisions == 0
    assert record.stopped_s > 0.0  # it came to a stop behind the car


def test_records_carry_identity_metrics_and_wall_clock_keys():
    record = run_episode(_spec(weather="rain-10mmh", filter="single:0.5", seed=3))
    row = record.to_dict()
    for key in ("scenario", "weather", "rig", "filter", "seed", "code_version", "distance_km",
                "duration_s", "frames", "hard_brakes", "phantom_brakes", "phantom_brake_sources",
                "missed_brakes", "collisions", "min_ttc_s", "fp_per_frame", "recall",
                "precision", "error"):  # fmt: skip
        assert key in row, key
    assert row["error"] is None and row["frames"] == 40 and row["seed"] == 3
    assert row["weather"] == "rain-10mmh" and row["filter"] == "single:0.5"
    # 4 s at no more than the 25 m/s start and desired speed (traffic may slow the ego)
    assert 0.5 * 0.1 < row["distance_km"] <= 0.1 * 1.01
    stages = row["wall_stage_ms"]
    assert {"traffic", "scene", "raycast", "weather", "detect", "filter", "plan", "act"} <= set(
        stages
    )
    assert [k for k in row if "wall" in k] == ["wall_s", "wall_stage_ms"]


def test_same_seed_same_records_and_serial_equals_two_workers(tmp_path):
    specs = [_spec(filter=f, seed=s) for f in ("paper", "single:0.3") for s in (0, 1)]
    serial = run_episodes(specs, tmp_path / "a.jsonl")
    again = run_episodes(specs)
    parallel = run_episodes(specs, tmp_path / "b.jsonl", workers=2)
    assert records_without_wall(serial) == records_without_wall(again)
    assert records_without_wall(serial) == records_without_wall(parallel)
    assert records_without_wall(read_records(tmp_path / "b.jsonl")) == records_without_wall(serial)
    # and the seed matters
    other = run_episodes([replace(s, seed=s.seed + 7) for s in specs])
    assert records_without_wall(other) != records_without_wall(serial)


def test_stage_streams_are_keyed_by_name_not_position():
    # Switching the weather on does not change the detector's or the sensors' draws.
    a, b = Pipeline(_spec()), Pipeline(_spec(weather="fog-100m"))
    assert a.traffic_seed == b.traffic_seed
    np.testing.assert_array_equal(
        a._sensor_rngs[0].standard_normal(5), b._sensor_rngs[0].standard_normal(5)
    )
    # the detector's draws for a frame: the same boxes and scores with or without fog
    from sim.scene import VehicleBox
    from tests.sim.frames import EGO_X, render

    cloud, _ = render([VehicleBox(7, EGO_X + 25.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5)])
    clear, foggy = a.detect(cloud, 4), b.detect(cloud, 4)
    assert len(clear.boxes) > 0
    np.testing.assert_array_equal(clear.boxes.scores, foggy.boxes.scores)
    np.testing.assert_array_equal(clear.boxes.centers, foggy.boxes.centers)
    # and another frame draws afresh, from its own stream
    assert not np.array_equal(a.detect(cloud, 5).boxes.centers, clear.boxes.centers)
    assert stream(0, "detector", 4).random() != stream(0, "detector", 5).random()


def test_each_sensor_of_a_rig_draws_its_own_weather():
    # The van's four sensors handed the same sweep: the rain's drops and range noise of
    # each are its own draws (one stream per sensor and frame), not one pattern four times.
    pipe = Pipeline(_spec(rig="van_4x32", weather="rain-25mmh"))
    state = pipe.traffic.reset(pipe.traffic_seed)
    pose = pipe.vehicle_to_world(state)
    scene, _ = pipe.scene(state)
    sweep = pipe.raycast(scene, pose, state)[0]
    first, second, *_ = pipe.apply_weather([sweep] * 4, pose, state, 0)
    changed = (first.range_m != sweep.range_m) & (second.range_m != sweep.range_m)
    assert changed.sum() > 1000
    # the same values on a beam changed by both would mean a shared stream (share 1.0)
    assert np.mean(first.range_m[changed] == second.range_m[changed]) < 0.2


def test_a_failing_episode_is_recorded_and_the_others_run_on(tmp_path):
    bad = _spec(detector=str(tmp_path / "nowhere"))
    records = run_episodes([_spec(seed=1), bad, _spec(seed=2)], tmp_path / "r.jsonl")
    assert [r.error is None for r in records] == [True, False, True]
    assert "neither 'mock'" in records[1].error and records[1].seed == 0
    assert len(read_records(tmp_path / "r.jsonl")) == 3


def test_run_command_writes_records_summary_and_manifest(tmp_path, capsys):
    out = tmp_path / "run"
    code, text, err = run(
        capsys, "run", "--scenario", "empty-road", "--filter", "paper", "--filter", "single:0.5",
        "--seeds", "0-1", "--duration-s", "2", "-q", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    records = read_records(out / "records.jsonl")
    assert sorted((r.filter, r.seed) for r in records) == [
        ("oracle", 0), ("oracle", 1), ("paper", 0), ("paper", 1), ("single:0.5", 0),
        ("single:0.5", 1),
    ]  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert [g["filter"] for g in summary["groups"]] == ["oracle", "paper", "single:0.5"]
    rate = summary["groups"][0]["rates"]["phantom_brakes"]["per_1000_km"]
    assert rate["count"] == 0 and rate["high"] > 0  # an upper bound
    # single:0.5 against the first filter, seed by seed
    assert {c["filter"] for c in summary["comparisons"]} == {"single:0.5"}
    assert {c["reference"] for c in summary["comparisons"]} == {"paper"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["parameters"]["episodes"]) == 6 and manifest["code_version"]["package"]
    assert "phantom /1000 km" in text and "<=" in text and "paired by seed" in text


def test_run_frames_out_writes_each_episode_as_a_kitti_dataset_that_eval_reads(tmp_path, capsys):
    out = tmp_path / "run"
    code, _, err = run(
        capsys, "run", "--scenario", "stopped-car", "--filter", "paper", "--filter", "oracle",
        "--seeds", "0", "--duration-s", "1", "--frames-out", "-q", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    # the oracle senses nothing: only the paper filter's episode has frames
    (episode,) = (out / "frames").iterdir()
    assert episode.name == "stopped-car_clear_car_1x32_paper_s0"
    for sub in ("velodyne", "label_2", "calib", "points", "detections"):
        assert len(list((episode / sub).iterdir())) == 10, sub
    # the stopped car 60 m ahead is labelled in every frame, and eval scores the detections
    labels = (episode / "label_2" / "000000.txt").read_text()
    assert labels.startswith("Car ")
    code, text, err = run(
        capsys, "eval", "--det", episode / "detections", "--gt", episode / "label_2", "--json",
        "--classes", "Car",
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(text)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--scenario", "stoped-car"], "stopped-car"),
        (["--filter", "singel:0.5"], "single"),
        (["--rig", "tricycle"], "valid: car_1x32"),
        (["--detector", "mystery"], "neither 'mock'"),
        (["--weather", "fgo:visibility_m=50"], "fog"),
        (["--confirm", "2/x"], "--confirm"),
    ],
)
def test_run_bad_input_names_the_valid_choices(argv, match, tmp_path, capsys):
    one_line_error(capsys, "run", *argv, "--duration-s", "1", "-o", tmp_path / "o", match=match)
    assert not (tmp_path / "o").exists()


def test_run_params_file_error_names_the_field(tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"schema_version": 1, "model": {"type": "constant", "vale": 1}}))
    one_line_error(capsys, "run", "--filter", str(params), "-o", tmp_path / "o", match="vale")


def test_gymnasium_environment_passes_the_checker_and_is_deterministic():
    gymnasium = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    import scenarios.env  # noqa: F401  (registers the id)

    env = gymnasium.make("AdaThreshLidar-v0", situation="stopped-car", duration_s=2.0)
    check_env(env.unwrapped, skip_render_check=True)
    # seed 7 paints the stopped car white: a black one (seed 5) is invisible at 60 m
    first, _ = env.reset(seed=7)
    steps = [env.step(np.array([-1.0], np.float32)) for _ in range(5)]
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(first["detections"], again["detections"])
    for obs, reward, *_ in steps:
        assert obs["detections"].shape == (32, 8) and obs["mask"].dtype == np.int8
        assert reward <= 1.0 + 1e-9
    # the stopped car 60 m ahead is in view and kept by the paper filter at some point
    assert any(obs["mask"].any() for obs, *_ in steps) or first["mask"].any()
    # info: the true gap and TTC to it, closing at 25 m/s (the gap 2.5 m shorter per frame,
    # less what the agent's -1 m/s^2 takes off), and the oracle's command for this frame
    _, info = env.reset(seed=7)
    infos = [info] + [step[-1] for step in steps]
    gaps = np.array([i["gap_m"] for i in infos])
    assert 50.0 < gaps[0] < 60.0 and np.all(np.diff(gaps) < -2.3) and np.all(np.diff(gaps) > -2.6)
    assert all(i["ttc_s"] == pytest.approx(i["gap_m"] / 25.0, rel=0.1) for i in infos)
    assert all(np.isfinite(i["oracle_accel_mps2"]) for i in infos)


def test_gymnasium_environment_is_registered_as_the_readme_says():
    gymnasium = pytest.importorskip("gymnasium")
    from adathresh.types import InputError
    from scenarios.env import MAX_EPISODE_STEPS
    from sim.control import EGO_LIMITS

    env = gymnasium.make("AdaThreshLidar-v0")
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS == 199
    # a bad spec fails at make, not at reset
    for bad in ({"weather": "fog:visibility_m=-1"}, {"filter": "single:2"}, {"situation": "x"}):
        with pytest.raises(InputError):
            gymnasium.make("AdaThreshLidar-v0", **bad)
    # action bounds are the rig's limits, and the README quotes them
    readme = README.read_text()
    for rig, kind in (("car_1x32", "car"), ("bus_6x32", "bus")):
        space = gymnasium.make("AdaThreshLidar-v0", rig=rig).action_space
        limits = EGO_LIMITS[kind]
        assert (space.low[0], space.high[0]) == (
            pytest.approx(-limits.max_decel_mps2),
            pytest.approx(limits.max_accel_mps2),
        )
        assert re.search(rf"\| {kind} \|\s+{limits.max_accel_mps2:g} \|", readme)
        assert f"{kind} -{limits.max_decel_mps2:g} to {limits.max_accel_mps2:g}" in readme


def test_demo_compares_the_filters_per_weather(tmp_path, capsys):
    from scenarios.demo import DEMO_FILTERS, DEMO_WEATHERS

    code, text, err = run(
        capsys, "demo", "--seeds", "0", "--duration-s", "0.5", "--workers", "1", "-q",
        "-o", tmp_path / "demo",
    )  # fmt: skip
    assert code == 0, err
    records = read_records(tmp_path / "demo" / "records.jsonl")
    assert {(r.weather, r.filter) for r in records} == {
        (w, f) for w in DEMO_WEATHERS for f in DEMO_FILTERS
    }
    assert all(r.error is None for r in records)
    assert "clutter phantom /1000 km" in text and "dangerous / harmless" in text
    assert "paired by seed" in text and "needs 2,996 km" in text


# ------------------------------------------------------ the filters in closed loop
def test_at_city_speed_the_paper_filter_stops_where_fixed_thresholds_fail():
    # 60 m ahead at 14 m/s (50 km/h), on the car rig's HDL-32E with KITTI's density model:
    # the far car scores low, the paper filter keeps it from farther out than single 0.5
    # or 0.7 do. Over seeds 0-15 (measured with the constant-acceleration tracker of
    # 2026-12-25): collisions / dangerous missed brakes, paper 1 / 4, single 0.5 2 / 9,
    # single 0.7 6 / 15, the oracle 0 / 0. Seeds 11-13 show the order in 9 episodes.
    def outcome(filter_):
        runs = [run_episode(_stopped_car("car_1x32", 60.0, filter_, s, speed=14.0))
                for s in (11, 12, 13)]  # fmt: skip
        assert all(r.error is None for r in runs)
        return sum(r.collisions for r in runs), sum(r.missed_dangerous for r in runs)

    paper, half, strict = outcome("paper"), outcome("single:0.5"), outcome("single:0.7")
    assert paper == (0, 0)
    assert half[0] >= 1 and sum(half) > sum(paper)
    assert strict[0] >= 2


def test_behind_a_lead_braking_at_6_mps2_the_oracle_stops_in_time():
    # The catalogue's braking-lead: both at 25 m/s, 35.5 m bumper to bumper, the lead
    # stops from 2 s at 6 m/s^2 (52 m). On ground truth the ACC and the AEB stop the car
    # without contact.
    spec = load_catalog().get("braking-lead-car").specs(["oracle"])[0]
    record = run_episode(spec)
    assert record.error is None and record.collisions == 0 and record.oracle_brakes >= 1
    assert record.min_ttc_s is not None and 0.5 < record.min_ttc_s < 2.0


def test_behind_a_tracked_lead_braking_at_6_mps2_the_production_stack_stops_in_time():
    # Seed 0 behind the paper filter: the lead's track is confirmed 0.4 s before it brakes.
    # Its constant-acceleration track follows the braking within 0.5 m/s (a
    # constant-velocity one lagged 4 m/s) and reports about -5 m/s^2, and the brake threat
    # with the lead's deceleration engages the partial stage 1.7 s before the TTC does: the
    # ego stops 1.8 m short (it hit the lead at 6 m/s before). Over seeds 0-9 the collisions
    # are 5 of 10 (paper) and 7 of 10 (single 0.5), 10 and 10 before, 0 on ground truth:
    # those left are a lead 41 m ahead that the HDL-32E's boxes score 0.1-0.4 for 3 s, so
    # the filter keeps it only once it is 1-2 s into its braking
    spec = load_catalog().get("braking-lead-car").specs(["paper"])[0]
    record = run_episode(spec)
    assert record.error is None and record.collisions == 0 and record.phantom_brakes == 0
    assert record.min_ttc_s is not None and record.min_ttc_s > 0.5


def test_the_warm_up_starts_the_clock_in_equilibrium_with_tracks():
    def first_second(seed, stack, warmup_s=None):
        spec = EpisodeSpec(situation="highway-traffic", filter="oracle", seed=seed,
                           duration_s=1.0, warmup_s=warmup_s, stack=stack,
                           traffic=TrafficConfig(vehicles_count=20, duration_s=1.0))  # fmt: skip
        return min(frame.accel_mps2 for frame in Pipeline(spec).frames())

    # with the oracle driving, no brake beyond comfort (4.05 m/s^2) in the first counted
    # second of 16 seeds, even with the raw stack's unlimited IDM; spawned straight into
    # the clock, the same IDM brakes beyond comfort in most of them
    for stack in ("raw", "production"):
        assert min(first_second(s, stack) for s in range(16)) > -1.0
    assert sum(first_second(s, "raw", 0.0) < -4.05 for s in range(16)) >= 8
    # the stack saw the last two seconds of the warm-up: confirmed tracks at frame 0
    spec = EpisodeSpec(situation="highway-traffic", filter="single:0.3", duration_s=0.1,
                       traffic=TrafficConfig(vehicles_count=20, duration_s=0.1))  # fmt: skip
    assert len(next(Pipeline(spec).frames()).obstacles) > 0
    assert len(next(Pipeline(replace(spec, warmup_s=0.0)).frames()).obstacles) == 0


def test_in_fog_everyone_drives_within_the_domain_speeds_the_oracle_as_the_stack():
    spec = _spec(weather="fog-50m", filter="paper", seed=3)
    human, ego = domain_speeds(spec, rig_preset(spec.rig), parse_spec(spec.weather))
    assert human == pytest.approx(11.8, abs=0.05)
    assert 10.0 < ego <= human  # 10.5: the HDL-32E sees a median-paint car to 18 m
    clear = domain_speeds(spec, rig_preset(spec.rig), parse_spec("clear"))
    assert min(clear) > spec.traffic.ego_speed_mps  # clear air: nothing binds
    for filter_ in ("paper", "oracle"):
        frames = list(Pipeline(replace(spec, filter=filter_)).frames())
        fastest = max(f.state.ego.speed_mps for f in frames)
        assert ego - 1.0 < fastest <= ego + 0.05
        others = [a.speed_mps for f in frames for a in f.state.actors]
        assert len(others) > 100
        assert max(others) <= human + 0.05


def test_fog_phantom_brakes_are_attributed_to_fog_and_the_paper_filter_has_fewer():
    # the raw stack brakes for the fog boxes around the ego at once; the production
    # stack does not (they reach behind its bumper: no forward target), the same episodes
    def fog(filter_, seed, stack="raw"):
        return EpisodeSpec(
            scenario="empty-road", situation="empty-road", weather="fog:visibility_m=30",
            filter=filter_, seed=seed, duration_s=6.0, stack=stack,
            traffic=TrafficConfig(duration_s=6.0),
        )  # fmt: skip

    low = run_episodes([fog("single:0.3", s) for s in (0, 1)])
    paper = run_episodes([fog("paper", s) for s in (0, 1)])
    assert sum(r.phantom_brakes for r in low) >= 2
    for r in low:
        assert dict(r.phantom_brake_sources).get("FOG", 0) >= r.phantom_brakes > 0, r
        assert r.cause("clutter") == r.phantom_brakes
    production = run_episodes([fog("single:0.3", s, "production") for s in (0, 1)])
    assert sum(r.phantom_brakes for r in production) == 0
    # the same episodes under the paper filter (same fog for a seed): fewer fog boxes
    # kept; the raw stack brakes once an episode on the first of them under either
    assert sum(r.phantom_brakes for r in paper) <= sum(r.phantom_brakes for r in low)
    kept = [sum(r.false_positives for r in runs) for runs in (paper, low)]
    assert kept[0] < 0.6 * kept[1]  # 424 and 898 when this was written


def test_vegetation_phantom_brakes_are_attributed_to_vegetation():
    def bushes(stack):
        return [
            EpisodeSpec(
                scenario="empty-road",
                situation="empty-road",
                weather="vegetation-dense",
                filter=f,
                seed=s,
                duration_s=6.0,
                stack=stack,
                rig="bus_6x32",
                traffic=TrafficConfig(duration_s=6.0),
            )  # fmt: skip
            for f in ("single:0.3", "paper")
            for s in (1, 2)
        ]

    # the bus, whose corridor ends 0.22 m short of its lane's edge (the car's 0.6 m, which
    # bushes beyond the road edge no longer reach): the raw stack brakes for the bushes
    # (10 phantom brakes in these 4 episodes when this was written), every one of them
    # attributed to vegetation; the production stack's tracks let at most one through on
    # an empty road (1: single 0.3's seed 1)
    raw = run_episodes(bushes("raw"))
    assert sum(r.false_positives for r in raw) > 0  # bushes make detections
    assert sum(r.phantom_brakes for r in raw) >= 3
    for r in raw:
        assert dict(r.phantom_brake_sources).get("VEGETATION", 0) == r.phantom_brakes, r
        assert r.cause("clutter") == r.phantom_brakes
    production = run_episodes(bushes("production"))
    assert sum(r.phantom_brakes for r in production) <= 1
    assert all(r.cause("clutter") == r.phantom_brakes for r in production)


def test_detection_objects_is_the_majority_vehicle_of_each_detection():
    """Against a per-detection count: most vehicle points win, ties go to the lower id."""
    from collections import Counter
    from types import SimpleNamespace

    from scenarios.pipeline import detection_objects
    from sim.lidar_data import Source

    class Detections(SimpleNamespace):
        def __len__(self):
            return self.m

    rng = np.random.default_rng(5)
    vehicle = int(Source.VEHICLE)
    for _ in range(200):
        n, m = int(rng.integers(1, 400)), int(rng.integers(1, 12))
        point_detection = rng.integers(-1, m, n).astype(np.int32)
        source = rng.choice([int(Source.NONE), int(Source.GROUND), vehicle], n).astype(np.uint8)
        object_id = rng.choice(rng.integers(-1, 10**6, int(rng.integers(1, 6))), n)
        # the last box is a duplicate of the first: no points, the first's object
        owner = np.r_[np.arange(m), 0].astype(np.int32)
        got = detection_objects(
            Detections(m=m + 1, point_detection=point_detection, owner=owner),
            SimpleNamespace(source=source, object_id=object_id.astype(np.int32)),
        )
        assert got[m] == got[0]
        for d in range(m):
            votes = Counter(object_id[(point_detection == d) & (source == vehicle)].tolist())
            best = max(votes.values(), default=0)
            assert got[d] == (min(k for k, v in votes.items() if v == best) if votes else -1)


def test_the_bus_boxes_no_bush_into_the_space_its_sensors_saw_through():
    # Beside the bus, a candidate's box reaches no nearer the bus's side than its points
    # (with the box noise of a candidate of 30 or more points within 60 m: under 0.5 m);
    # before sim.detector.clear_of_seen_space, bush boxes in these 4 s reached up to 1.65 m
    # beyond their points, 19 of them more than 0.5 m
    spec = EpisodeSpec(scenario="empty-road", situation="empty-road", weather="vegetation-dense",
                       filter="paper", seed=13, duration_s=4.0, rig="bus_6x32",
                       traffic=TrafficConfig(duration_s=4.0))  # fmt: skip
    beyond = []
    for frame in Pipeline(spec, closed_loop=True).frames():
        d = frame.detections
        for i in np.flatnonzero(d.owner == np.arange(len(d.owner))):  # first proposals
            xyz = frame.cloud.xyz_m[d.point_detection == i]
            if len(xyz) < 30 or xyz[:, 0].min() <= 0.0 or xyz[:, 0].max() > 60.0:
                continue
            (length, width, _), yaw = d.boxes.sizes[i], d.boxes.yaw[i]
            reach = abs(length / 2 * np.sin(yaw)) + abs(width / 2 * np.cos(yaw))
            y = d.boxes.centers[i, 1]
            if xyz[:, 1].min() > 1.5:  # wholly to the left of the bus's sensors
                beyond.append(xyz[:, 1].min() - (y - reach))
            elif xyz[:, 1].max() < -1.5:
                beyond.append(y + reach - xyz[:, 1].max())
    assert len(beyond) > 300  # the bushes beside the bus
    assert max(beyond) < 0.5
