"""``adathresh weather``: the weather models' parameters, units, defaults and ranges."""

from __future__ import annotations

NAME = "weather"
HELP = "weather models: parameters, units, defaults, ranges"


def add_arguments(p) -> None:
    p.add_argument("--list", action="store_true", help="every model, its parameters and presets")
    p.add_argument(
        "--check",
        metavar="SPEC",
        help="validate a spec, e.g. fog:visibility_m=50, and print it with every parameter "
        "and the speeds it allows each rig",
    )


def run(args) -> int:
    from adathresh.types import InputError
    from weather import PRESETS, describe_models, parse_spec

    if args.check is not None:
        if not args.check.strip():
            raise InputError("--check: the spec is empty; 'clear' is the spec for no weather")
        print(f"{args.check}: valid, as {parse_spec(args.check).text(full=True)}")
        print(domain_speeds_text(args.check))
        return 0
    print(describe_models())
    print("\npresets: " + ", ".join(PRESETS))
    return 0


def _speed(speed_mps: float) -> str:
    return "no limit" if speed_mps == float("inf") else f"{speed_mps:.1f} m/s"


def domain_speeds_text(spec: str) -> str:
    """The speeds a weather allows (:mod:`sim.odd`): the human drivers', then each rig's
    under its production stack, with how far its sensors see a median-paint car and how
    far a car's rear face keeps the rings of points the detector needs
    (:func:`sim.odd.ring_range_m`, which the speeds do not yet count)."""
    from scenarios.pipeline import RIG_EGO_TYPE, EpisodeSpec, domain_speeds
    from sim.lidar import rig_preset
    from sim.odd import DETECTION_RINGS, ring_range_m, sensing_range_m
    from weather import parse_spec

    weather = parse_spec(spec)
    lines = []
    for name in RIG_EGO_TYPE:
        rig = rig_preset(name)
        human, ego = domain_speeds(EpisodeSpec(rig=name, weather=spec), rig, weather)
        seen = sensing_range_m(rig, weather.atmospheric_extinction_per_m)
        rings = ring_range_m(rig)
        lines.append(
            f"  {name}: {_speed(ego)} (sees a median-paint car to {seen:.0f} m; "
            f"{DETECTION_RINGS} rings on a car's rear face to {rings:.0f} m, not counted)"
        )
    return "\n".join([f"speeds it allows: human drivers {_speed(human)}", *lines])
