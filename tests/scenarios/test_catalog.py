"""The scenario catalogue: its content, validation on load, appending, the CLI."""

import json
import math

import pytest

from adathresh.types import InputError
from scenarios.catalog import (
    BUILTIN,
    CatalogEntry,
    append_entries,
    load_catalog,
    parse_catalog,
)
from scenarios.records import read_records
from sim.control import ego_limits
from sim.lidar import rig_preset
from sim.traffic import VEHICLE_CLASSES
from tests.scenarios.helpers import one_line_error, run
from weather import parse_spec


@pytest.fixture(scope="module")
def catalog():
    return load_catalog([])


def _weathers(catalog, model, field):
    out = set()
    for e in catalog:
        params = getattr(parse_spec(e.weather), model)
        if params is not None:
            out.add(getattr(params, field))
    return out


def test_the_catalogue_covers_the_situations_and_weathers_of_the_issue(catalog):
    situations = {e.situation for e in catalog}
    scripted = {"stopped-car", "slow-lead", "cut-in", "braking-lead"}
    assert situations == {"highway-traffic", "empty-road", *scripted}
    assert {300, 100, 50, 25} <= _weathers(catalog, "fog", "visibility_m")
    assert {2.5, 10, 25, 50} <= _weathers(catalog, "rain", "rate_mm_h")
    assert _weathers(catalog, "snow", "rate_mm_h")
    rains = [(e, parse_spec(e.weather).rain) for e in catalog]
    spray = [e for e, rain in rains if rain is not None and math.isfinite(rain.spray_visibility_m)]
    assert any(dict(e.traffic_config().vehicle_mix).get("truck", 0) > 0 for e in spray)
    assert any(dict(e.params).get("vehicle_class") == "truck" for e in spray)
    veg = [e for e in catalog if parse_spec(e.weather).vegetation is not None]
    assert any(e.situation == "empty-road" and parse_spec(e.weather).fog is None for e in veg)
    assert any(parse_spec(e.weather).fog is not None for e in veg)  # fog + vegetation
    rain_stop = [e for e in catalog if e.situation == "stopped-car" and parse_spec(e.weather).rain]
    assert any(dict(e.params)["distance_m"] == 120 and e.rig == "car_1x32" for e in rain_stop)
    assert {e.rig for e in catalog} == {"car_1x32", "van_4x32", "bus_6x32"}
    assert "fog-50m-stopped-car-bus" in catalog
    for e in catalog:
        assert e.id.endswith("-" + e.ego_type) and e.description and "\n" not in e.description


def test_the_smoke_subset_is_small_and_short(catalog):
    smoke = catalog.smoke()
    assert 6 <= len(smoke) <= 8
    assert all(e.smoke_duration_s <= 10 and len(e.smoke_seeds) == 1 for e in smoke)
    # the smoke matrix (3 filters: paper, single 0.5, the oracle) stays well inside make test
    assert sum(e.smoke_duration_s * len(e.smoke_seeds) * 3 for e in smoke) <= 180


def test_every_stopped_car_can_be_stopped_for_by_its_rig(catalog):
    """Delay, brake build-up and the rig's maximum deceleration: the stop fits the gap."""
    for e in (e for e in catalog if e.situation == "stopped-car"):
        limits = ego_limits(e.ego_type)
        v = e.traffic_config().ego_speed_mps
        a = limits.max_decel_mps2
        stop_m = v * limits.delay_s + v * (a / limits.brake_jerk_mps3) / 2 + v**2 / (2 * a)
        lead = VEHICLE_CLASSES[dict(e.params).get("vehicle_class", "car")].length_m
        gap_m = dict(e.params)["distance_m"] - (rig_preset(e.rig).vehicle_length_m + lead) / 2
        assert stop_m < gap_m, (e.id, stop_m, gap_m)


def test_entries_make_the_episode_specs_they_describe(catalog):
    e = catalog.get("fog-50m-stopped-car-bus")
    spec = e.spec("single:0.5", 7)
    assert (spec.scenario, spec.situation, spec.rig, spec.weather) == (
        "fog-50m-stopped-car-bus", "stopped-car", "bus_6x32", "fog-50m"
    )  # fmt: skip
    assert dict(spec.situation_params) == {"distance_m": 120.0}
    assert spec.seed == 7 and spec.filter == "single:0.5"
    assert spec.duration_s == spec.traffic.duration_s == e.duration_s == 14.0
    smoke = e.spec("paper", 0, smoke=True)
    assert smoke.duration_s == smoke.traffic.duration_s == e.smoke_duration_s
    specs = e.specs(["paper", "oracle"])
    assert [(s.filter, s.seed) for s in specs] == [(f, s) for f in ("paper", "oracle")
                                                  for s in e.seeds]  # fmt: skip


def test_entries_round_trip_through_their_toml(catalog):
    for e in catalog:
        (back,) = parse_catalog(e.to_toml(), "snippet")
        assert back == e
        assert hash(back) == hash(e)  # the full matrix caches each scenario's oracle by entry


def test_a_nested_table_is_frozen_however_it_is_written(catalog):
    # a table of a table (the spray scenarios' vehicle mix) was kept as a dict: the entry
    # was unhashable and `adathresh golden --full` failed at its oracle's cache
    e = catalog.get("spray-trucks-highway-car")
    assert dict(e.traffic)["vehicle_mix"] == (("car", 0.5), ("truck", 0.5))
    table = "{ car = 0.5, truck = 0.5 }"
    for written in ("{ truck = 0.5, car = 0.5 }", '[["car", 0.5], ["truck", 0.5]]'):
        (back,) = parse_catalog(e.to_toml().replace(table, written), "snippet")
        assert back == e and hash(back) == hash(e), written


GOOD = """
[[scenario]]
id = "x"
description = "a test entry"
situation = "stopped-car"
params = { distance_m = 70.0 }
"""


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (GOOD + "colour = 'red'\n", "scenario #1 ('x'): unknown key(s) colour; valid: id,"),
        (GOOD.replace("stopped-car", "stoped-car"), "situation: unknown 'stoped-car'; valid:"),
        (GOOD.replace("distance_m", "distnce_m"), "params: scenario stopped-car: unknown param"),
        (GOOD.replace("70.0", "-5.0"), "stopped-car.distance_m: -5 is outside (0, 5000] m"),
        (GOOD + "rigs = ['tricycle']\n", "rigs: unknown rig 'tricycle'; valid: car, van, bus"),
        (GOOD + "weather = 'fog:visibilty_m=50'\n", "weather: weather spec 'fog:visibilty_m=50'"),
        (GOOD + "weather = 'fog:visibility_m=-5'\n", "visibility_m"),
        (GOOD + "traffic = { lanes = 3 }\n", "traffic: unknown field(s) lanes; valid: lanes_count"),
        (GOOD + "traffic = { lanes_count = 0 }\n", "traffic: lanes_count: 0 is outside"),
        (GOOD + "seeds = [0, -1]\n", "seeds: expected a non-empty list of integers >= 0"),
        (GOOD + "seeds = '0-9'\n", "seeds: expected a list of seeds"),
        (GOOD + "smoke = 'yes'\n", "smoke: must be true or false"),
        (GOOD + "duration_s = 0\n", "('x'): scenario x-car: duration_s: 0 is outside (0, 36000] s"),
        (
            GOOD + "duration_s = 90000\n",
            "scenario x-car: duration_s: 90000 is outside (0, 36000] s",
        ),
        (
            GOOD + "smoke_duration_s = -1\n",
            "smoke_duration_s: duration_s: -1 is outside (0, 36000] s",
        ),
        (GOOD + "by_rig.bus = { smoke = true }\n", "by_rig: bus not in rigs ['car']"),
        (GOOD + "by_rig.car = { rigs = ['bus'] }\n", "by_rig.car: unknown key(s) rigs"),
        (GOOD.replace('id = "x"', 'id = "Fog 50"'), "scenario id: 'Fog 50-car' must be"),
        (GOOD.replace('description = "a test entry"\n', ""), "('x'): missing key description"),
        (GOOD + GOOD, "scenario id 'x-car' appears more than once"),
        ("[defaults]\nspeed = 3\n" + GOOD, "[defaults]: unknown key(s) speed"),
        ("[[scenarios]]\nid = 'x'\n", "unknown key(s) scenarios"),
        ("[[scenario]\n", "not valid TOML"),
    ],
)
def test_a_bad_entry_is_an_error_naming_the_entry_and_the_field(text, match):
    with pytest.raises(InputError) as info:
        parse_catalog(text, "user.toml")
    message = str(info.value)
    assert message.startswith("user.toml: ") and match in message, message


def test_an_unknown_id_suggests_the_near_ones(catalog):
    with pytest.raises(InputError, match="did you mean stopped-car-car"):
        catalog.get("stoped-car-car")
    assert catalog.resolve("stopped-car") == CatalogEntry(
        "stopped-car", "the stopped-car situation", situation="stopped-car"
    )


def test_appending_keeps_the_file_and_refuses_clashes(tmp_path, catalog):
    user = tmp_path / "mine.toml"
    user.write_text("# my scenarios\n" + GOOD)
    found = catalog.get("stopped-car-car").with_changes(
        id="found-1-car", description="found", params={"distance_m": 45.5}, seeds=[3]
    )
    append_entries(user, [found])
    text = user.read_text()
    assert text.startswith("# my scenarios\n") and text.count("[[scenario]]") == 2
    assert [e.id for e in load_catalog([user])][-2:] == ["x-car", "found-1-car"]
    assert load_catalog([user]).get("found-1-car") == found
    for clash in ("found-1-car", "stopped-car-car"):  # with itself, with the built-in catalogue
        with pytest.raises(InputError, match="appears more than once"):
            append_entries(user, [found.with_changes(id=clash)])
    assert user.read_text() == text


def test_with_changes_merges_traffic_and_validates(catalog):
    e = catalog.get("spray-trucks-highway-car")
    changed = e.with_changes(traffic={"lanes_count": 2})
    assert dict(changed.traffic) == {**dict(e.traffic), "lanes_count": 2}
    with pytest.raises(InputError, match="scenario spray-trucks-highway-car: rig: unknown"):
        e.with_changes(rig="bike")


# ------------------------------------------------------------------- CLI
def test_scenarios_lists_every_id_on_one_line(capsys, catalog):
    code, out, _ = run(capsys, "scenarios")
    assert code == 0
    lines = out.strip().splitlines()
    assert [line.split()[0] for line in lines[:-1]] == catalog.ids
    assert all(e.description in line for e, line in zip(catalog, lines, strict=False))
    code, out, _ = run(capsys, "scenarios", "--smoke")
    assert [line.split()[0] for line in out.strip().splitlines()[:-1]] == [
        e.id for e in catalog.smoke()
    ]


def test_scenarios_add_appends_to_the_user_catalogue_and_run_finds_it(tmp_path, capsys):
    entries, user = tmp_path / "found.toml", tmp_path / "mine.toml"
    entries.write_text(GOOD.replace('id = "x"', 'id = "near-stop"') + "duration_s = 2.0\n")
    code, out, err = run(capsys, "scenarios", "--catalog", user, "--add", entries)
    assert code == 0, err
    assert "near-stop-car" in out and "near-stop" in user.read_text()
    code, out, _ = run(capsys, "scenarios", "--catalog", user)
    assert out.splitlines()[-2].startswith("near-stop-car")
    code, _, err = run(capsys, "run", "--catalog", user, "--scenario", "near-stop-car",
                       "-q", "-o", tmp_path / "run")  # fmt: skip
    assert code == 0, err
    record, oracle = read_records(tmp_path / "run" / "records.jsonl")
    assert (record.filter, oracle.filter) == ("paper", "oracle")  # the floor beside it
    assert (record.scenario, record.frames, record.seed) == ("near-stop-car", 20, 0)
    # a bad entry: one line naming it, the catalogue untouched
    before = user.read_text()
    entries.write_text(GOOD.replace("stopped-car", "stoped-car"))
    one_line_error(capsys, "scenarios", "--catalog", user, "--add", entries, match="stoped-car")
    assert user.read_text() == before


def test_scenarios_add_never_writes_into_the_installed_package(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("ADATHRESH_CATALOG", raising=False)
    entries = tmp_path / "found.toml"
    entries.write_text(GOOD.replace('id = "x"', 'id = "near-stop"'))
    builtin = BUILTIN.read_text()
    one_line_error(capsys, "scenarios", "--add", entries, match="--catalog FILE")
    assert BUILTIN.read_text() == builtin


def test_run_takes_a_catalogue_id_and_explicit_flags_override_it(tmp_path, capsys):
    code, _, err = run(capsys, "run", "--scenario", "rain-25mmh-stopped-car-car",
                       "--duration-s", "1", "--seeds", "4", "-q", "-o", tmp_path / "a")  # fmt: skip
    assert code == 0, err
    record, _ = read_records(tmp_path / "a" / "records.jsonl")
    assert (record.scenario, record.weather, record.rig, record.seed, record.frames) == (
        "rain-25mmh-stopped-car-car", "rain-25mmh", "car_1x32", 4, 10
    )  # fmt: skip
    code, _, err = run(capsys, "run", "--scenario", "rain-25mmh-stopped-car-car", "--weather",
                       "clear", "--rig", "van_4x32", "--duration-s", "1", "--seeds", "4",
                       "--speed-mps", "10", "-q", "-o", tmp_path / "b")  # fmt: skip
    assert code == 0, err
    record, _ = read_records(tmp_path / "b" / "records.jsonl")
    assert (record.weather, record.rig) == ("clear", "van_4x32")
    assert record.distance_km * 1000 == pytest.approx(10 * 0.1 * 10.0, rel=0.1)
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    episode, _ = manifest["parameters"]["episodes"]  # and the oracle's
    assert episode["situation_params"] == [["distance_m", 120.0]]


def test_run_refuses_an_unknown_id_in_one_line(tmp_path, capsys):
    one_line_error(capsys, "run", "--scenario", "fog-51m-highway-car", "-o", tmp_path / "o",
                   match="did you mean fog-50m-highway-car")  # fmt: skip


def test_the_catalogue_ships_as_package_data():
    import tomllib

    doc = tomllib.loads((BUILTIN.parent.parent / "pyproject.toml").read_text())
    assert BUILTIN.name in doc["tool"]["setuptools"]["package-data"]["scenarios"]


def test_every_data_file_is_in_a_declared_package():
    # a data directory must be a package of its own in the packages list (setuptools
    # warns, and will stop shipping it, otherwise) with its files in package-data
    import fnmatch
    import tomllib

    root = BUILTIN.parent.parent
    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    for folder in (root / "scenarios" / "golden", root / "sim" / "data"):
        package = ".".join(folder.relative_to(root).parts)
        assert package in setup["packages"]
        patterns = setup["package-data"][package]
        for path in folder.iterdir():
            assert any(fnmatch.fnmatch(path.name, p) for p in patterns), path
