"""The domain's speeds (sim.odd): closed forms, AASHTO's published numbers, the rigs' ranges."""

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.special import lambertw

from adathresh.types import InputError
from sim import odd
from sim.control import EGO_LIMITS
from sim.detector import GroundConfig
from sim.lidar import rig_preset
from sim.traffic import TrafficConfig
from weather.fog import LN20, extinction_per_m, visibility_m
from weather.spec import parse_spec


@pytest.mark.parametrize("reaction_s", [0.0, 0.7, 2.5])
@pytest.mark.parametrize("decel", [1.5, 3.4, 8.0])
def test_the_assured_speed_stops_in_exactly_its_distance(reaction_s, decel):
    distance = np.array([0.5, 5.0, 18.3, 60.0, 400.0])
    speed = odd.assured_speed_mps(distance, reaction_s, decel)
    np.testing.assert_allclose(odd.stopping_distance_m(speed, reaction_s, decel), distance)
    assert np.all(np.diff(speed) > 0)
    assert odd.assured_speed_mps(0.0, reaction_s, decel) == 0.0
    assert odd.assured_speed_mps(-3.0, reaction_s, decel) == 0.0
    assert odd.assured_speed_mps(math.inf, reaction_s, decel) == math.inf


def test_the_human_rule_is_aasshtos_stopping_sight_distance():
    # AASHTO Green Book 2018, Table 3-1 (computed values, level road): 50 km/h needs
    # 34.8 + 28.7 = 63.5 m, 100 km/h 69.5 + 114.7 = 184.2 m (its 0.039 V^2 / a rounds
    # 1 / (2 * 3.6^2) = 0.0386, so the exact kinematics are 1 % shorter)
    for kmh, aashto_m in ((50.0, 63.5), (100.0, 184.2)):
        distance = odd.stopping_distance_m(kmh / 3.6, odd.HUMAN_REACTION_S, odd.HUMAN_DECEL_MPS2)
        assert distance == pytest.approx(aashto_m, rel=0.012)
    # 50 m of fog: 11.8 m/s (42 km/h), under the StVO's 50 km/h below 50 m of visibility
    fog_50 = odd.human_speed_mps(50.0)
    assert fog_50 == pytest.approx(11.8, abs=0.05)
    assert fog_50 < 50 / 3.6
    assert odd.human_speed_mps(math.inf) == math.inf
    # the air's visibility: Koschmieder's both ways, fog's, rain's and snow's extinction summed
    assert visibility_m(extinction_per_m(50.0)) == pytest.approx(50.0)
    assert visibility_m(0.0) == math.inf and parse_spec("clear").visibility_m == math.inf
    storm = parse_spec("fog:visibility_m=300+rain:rate_mm_h=25")
    assert 1 / storm.visibility_m == pytest.approx(1 / 300 + storm.rain.extinction_per_m / LN20)
    visibilities = [15.0, 25.0, 50.0, 100.0, 300.0, 1000.0]
    speeds = [odd.human_speed_mps(v) for v in visibilities]
    assert np.all(np.diff(speeds) > 0)


def test_the_median_paint_is_the_coloured_cars():
    # shares black 0.19 (0.05), grey 0.15 (0.25), other 0.19 (0.35): the half falls in 0.35
    assert odd.median_paint_reflectivity() == 0.35


def test_the_sensing_range_is_the_lambert_w_range_less_the_setback():
    rig = rig_preset("car_1x32")
    sensor, pose = rig.sensors[0], rig.poses[0]
    setback = rig.front_bumper_x_m - pose[0, 3]
    clear = sensor.calibration.reference_range_m * math.sqrt(0.35 / 0.1)  # 70.2 m
    assert odd.sensing_range_m(rig, 0.0) == pytest.approx(clear - setback)
    alpha = extinction_per_m(50.0)
    expected = lambertw(alpha * clear).real / alpha - setback
    assert odd.sensing_range_m(rig, alpha) == pytest.approx(expected)
    assert 15.0 < odd.sensing_range_m(rig, alpha) < 21.0
    # within the sensor's rated range: a mirror is not seen beyond it
    assert odd.sensing_range_m(rig, 0.0, signal=1e6) == pytest.approx(sensor.max_range_m - setback)
    ranges = [odd.sensing_range_m(rig, extinction_per_m(v)) for v in (25.0, 50.0, 100.0, 300.0)]
    assert np.all(np.diff(ranges) > 0)


@pytest.mark.parametrize("rig_name", ["car_1x32", "van_4x32", "bus_6x32", "car_1x64"])
def test_clear_air_holds_no_rig_below_the_highway_speed_and_fog_holds_every_one(rig_name):
    rig = rig_preset(rig_name)
    limits = EGO_LIMITS["bus" if rig_name == "bus_6x32" else "car"]
    assert odd.ego_speed_mps(rig, limits, 0.7, 2.0, 0.0) > 25.0
    fog = extinction_per_m(50.0)
    ego = odd.ego_speed_mps(rig, limits, 0.7, 2.0, fog)
    # the ego stops within what it sees, at its maximum deceleration after the build-up
    delay = 0.7 + odd.brake_buildup_s(limits)
    reach = odd.stopping_distance_m(ego, delay, limits.max_decel_mps2) + 2.0
    assert reach <= odd.sensing_range_m(rig, fog) + 1e-9


def test_the_ego_rule_binds_where_the_sensor_sees_less_than_a_human():
    # 300 m of fog: a human may go 37.5 m/s; the HDL-32E sees a median-paint car
    # to 43 m, so the car rig is held near 19 m/s
    rig, limits, fog = rig_preset("car_1x32"), EGO_LIMITS["car"], extinction_per_m(300.0)
    ego = odd.ego_speed_mps(rig, limits, 0.7, 2.0, fog)
    assert ego < odd.human_speed_mps(300.0)
    delay = 0.7 + 8.0 / (2 * 20.0)  # the car's brake builds up at 20 m/s^3 to 8 m/s^2
    assert odd.stopping_distance_m(ego, delay, 8.0) + 2.0 == pytest.approx(
        odd.sensing_range_m(rig, fog)
    )


@pytest.mark.parametrize(("decel", "jerk"), [(8.0, 20.0), (4.0, 8.0)])
def test_the_build_up_is_worth_half_its_duration_of_dead_time_on_the_safe_side(decel, jerk):
    # integrate a ramp to the full brake, then the full brake, from 10 m/s
    dt, v, x, a = 1e-5, 10.0, 0.0, 0.0
    while v > 0:
        a = min(decel, a + jerk * dt)
        v -= a * dt
        x += max(v, 0.0) * dt
    limits = replace(EGO_LIMITS["car"], max_decel_mps2=decel, brake_jerk_mps3=jerk,
                     hard_brake_decel_mps2=min(6.0, decel), comfort_decel_mps2=min(4.05, decel),
                     jerk_mps3=min(4.13, jerk))  # fmt: skip
    step = odd.stopping_distance_m(10.0, odd.brake_buildup_s(limits), decel)
    assert step - decel**3 / (24 * jerk**2) == pytest.approx(x, abs=1e-3)
    assert step >= x


def test_traffic_within_scales_every_driver_and_is_the_identity_in_clear_air():
    config = TrafficConfig()
    assert odd.traffic_within(config, math.inf, math.inf) == config
    assert odd.traffic_within(config, 30.0, 27.0) == config
    slow = odd.traffic_within(config, 11.8, 11.5)
    assert slow.other_speed_range_mps == pytest.approx((21.0 * 11.8 / 24.0, 11.8))
    assert slow.speed_limit_mps == 11.8
    assert slow.ego_speed_mps == 11.5
    assert replace(slow, speed_limit_mps=30.0, other_speed_range_mps=(21.0, 24.0),
                   ego_speed_mps=25.0) == config  # fmt: skip


def test_the_air_is_fog_rain_and_snow_not_the_bushes():
    assert parse_spec("clear").atmospheric_extinction_per_m == 0.0
    assert parse_spec("vegetation-dense").atmospheric_extinction_per_m == 0.0
    fog, rain = parse_spec("fog-50m"), parse_spec("rain-25mmh")
    both = parse_spec("fog-50m+rain-25mmh+vegetation-dense")
    assert both.atmospheric_extinction_per_m == pytest.approx(
        fog.fog.extinction_per_m + rain.rain.extinction_per_m
    )


def test_bad_kinematics_are_refused():
    with pytest.raises(InputError, match="decel_mps2"):
        odd.assured_speed_mps(10.0, 0.5, 0.0)
    with pytest.raises(InputError, match="reaction_s"):
        odd.assured_speed_mps(10.0, -0.1, 3.0)


README_ROWS = {
    "clear": "clear",
    "fog 300 m": "fog:visibility_m=300",
    "fog 100 m": "fog:visibility_m=100",
    "fog 50 m": "fog-50m",
    "fog 25 m": "fog:visibility_m=25",
    "rain 25 mm/h": "rain-25mmh",
    "snow (`snow`)": "snow",
}


def test_the_readme_table_of_speeds_is_what_weather_check_prints():
    from scenarios.cli.weather import domain_speeds_text
    from tests.test_readme import README

    text = README.read_text()
    for label, spec in README_ROWS.items():
        printed = domain_speeds_text(spec).splitlines()
        human = printed[0].split("human drivers ")[1]
        car, bus = (next(line for line in printed if line.startswith(f"  {n}:")) for n in
                    ("car_1x32", "bus_6x32"))  # fmt: skip

        def cell(line):
            speed, seen = re.match(r".*: ([\d.]+ m/s) .* to (\d+) m;", line).groups()
            return speed, seen

        (car_speed, car_seen), (bus_speed, bus_seen) = cell(car), cell(bus)
        row = re.search(rf"^  \| {re.escape(label)} \| (.*) \|$", text, re.M)
        assert row is not None, label
        cells = [c.strip() for c in row.group(1).split("|")]
        assert cells[0] == human, label
        assert cells[1].startswith(car_speed) and f"{car_seen} m)" in cells[1], label
        assert cells[2].startswith(bus_speed) and f"{bus_seen} m)" in cells[2], label


def test_the_hdl32e_keeps_two_rings_on_a_car_to_35_m_and_the_vlp32c_rigs_to_their_range():
    # the car's HDL-32E, 1.9 m up: its second beam below the horizon (-2.67 deg) leaves the
    # rear face's lower edge (the ground cut, 0.15 m) at 1.75 / tan(2.67 deg) from the
    # sensor, 37.6 m, 35.3 m ahead of the bumper; one ring lasts twice as far
    rig = rig_preset("car_1x32")
    ((sensor, pose),) = rig.front_sensors()
    below = np.sort(sensor.elevation_deg[sensor.elevation_deg < 0])[::-1]
    setback = rig.front_bumper_x_m - pose[0, 3]
    ground_cut = GroundConfig().height_m
    second = (pose[2, 3] - ground_cut) / math.tan(math.radians(-below[1])) - setback
    assert odd.ring_range_m(rig) == pytest.approx(second, abs=0.1)
    assert 34.0 < odd.ring_range_m(rig) < 36.0
    assert odd.rings_on_face(rig, second - 0.2, ground_cut, 1.5) == 2
    assert odd.rings_on_face(rig, second + 0.2, ground_cut, 1.5) == 1
    assert odd.ring_range_m(rig, 1) > 2 * odd.ring_range_m(rig)
    # the VLP-32C's beams crowd the horizon: two front sensors keep two rings to their range
    for name in ("van_4x32", "bus_6x32"):
        rig = rig_preset(name)
        assert odd.ring_range_m(rig) == max(s.max_range_m for s, _ in rig.front_sensors())
    # within the bus's blind zone (3.8 m) the front sensors' beams pass over the face
    bus = rig_preset("bus_6x32")
    assert odd.rings_on_face(bus, 1.0, ground_cut, 1.5) == 0
    with pytest.raises(InputError):
        odd.ring_range_m(rig, 0)
