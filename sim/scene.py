"""The 3D scene: static road geometry and the traffic's vehicles as analytic primitives.

Static part (built once per episode from the road layout): one ground plane
whose reflectivity depends on where a ray lands (asphalt, lane markings,
shoulders), a guardrail along each road edge, poles along the shoulders and
retroreflective sign boards on some of them (porous vegetation is
:mod:`weather.vegetation`'s).
Dynamic part (every frame): each vehicle's body (:class:`VehicleBox`), its
paint reflectivity, and the ego's own body, which occludes but returns nothing
(self-returns are cropped, as every real pipeline does).

Every primitive carries a tag; :class:`Scene` maps a tag to the object id,
the :class:`~sim.lidar_data.Source` class and the reflectivity at the hit point.

Reflectivities at 905 nm (diffuse, 0..1): asphalt 0.2, retroreflective lane
paint 0.7, grass shoulder 0.35, galvanised guardrail 0.5, poles 0.45,
retroreflective signs 0.9 (typical values, not measurements of a particular
road); vehicle paint drawn per vehicle by colour from published shares and
reflectances (:data:`PAINT_COLOURS`).

Vehicles are boxes, or a lower body and a narrower cabin (:data:`BODY_SHAPES`),
so that the points on a car follow its shape rather than fill its box.

Surfaces return ``reflectivity * cos(incidence)`` (Lambertian), except the
ground, whose rough texture scatters back more at grazing incidence than a
Lambertian surface: ``reflectivity * cos(incidence) ** ground_incidence_exponent``.
The default exponent 0 is KITTI's: the intensity of its ground returns
(``shared/data/kitti_real``) stays flat from 2 to 20 m while cos(incidence)
falls from 0.65 to 0.09, and with it the share of open rays that return
ground at 20-70 m matches the real frames' (:mod:`scenarios.fidelity`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from adathresh.types import InputError
from sim.lidar_data import Source
from sim.raycast.primitives import Primitives
from sim.traffic import RoadGeometry

GROUND_TAG = 0
"""Tag of the ground plane; object id -1, source GROUND."""

STRIPE_LENGTH_M = 3.0
STRIPE_PERIOD_M = 12.0
MARKING_WIDTH_M = 0.15


@dataclass(frozen=True)
class SceneConfig:
    """Roadside furniture and reflectivities (see the module docstring)."""

    shoulder_m: float = 2.5
    guardrail: bool = True
    guardrail_offset_m: float = 1.0
    guardrail_height_m: float = 0.75
    pole_spacing_m: float = 50.0
    pole_radius_m: float = 0.1
    pole_height_m: float = 8.0
    asphalt_reflectivity: float = 0.2
    ground_incidence_exponent: float = 0.0
    marking_reflectivity: float = 0.7
    shoulder_reflectivity: float = 0.35
    guardrail_reflectivity: float = 0.5
    pole_reflectivity: float = 0.45
    sign_spacing_m: float = 250.0
    sign_reflectivity: float = 0.9

    def __post_init__(self):
        for name in (
            "asphalt_reflectivity",
            "marking_reflectivity",
            "shoulder_reflectivity",
            "guardrail_reflectivity",
            "pole_reflectivity",
            "sign_reflectivity",
        ):
            if not 0 < getattr(self, name) <= 1:
                raise InputError(f"{name}: must lie in (0, 1]")
        if not 0 <= self.ground_incidence_exponent <= 1:
            raise InputError("ground_incidence_exponent: must lie in [0, 1]")
        for name in (
            "shoulder_m",
            "guardrail_offset_m",
            "guardrail_height_m",
            "pole_radius_m",
            "pole_height_m",
            "pole_spacing_m",
            "sign_spacing_m",
        ):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise InputError(f"{name}: must be a finite number > 0")


class BodyShape(NamedTuple):
    """A vehicle body as a lower box and an optional cabin, in fractions of its box.

    The body runs from ``clearance_m`` above the ground (the gap under the
    sills; wheels are not modelled) to ``beltline`` of the height; the
    cabin (windows and roof) from there to the top, ``cabin_length`` of
    the length, centred ``cabin_shift`` of the length ahead of the middle
    (negative: behind) and ``cabin_inset_m`` narrower on each side.
    ``beltline`` 1 is a single box.
    """

    clearance_m: float
    beltline: float
    cabin_length: float = 0.0
    cabin_shift: float = 0.0
    cabin_inset_m: float = 0.0


BODY_SHAPES = {
    "box": BodyShape(0.0, 1.0),
    "car": BodyShape(0.2, 0.6, 0.55, -0.05, 0.1),
    "van": BodyShape(0.2, 0.5, 0.75, -0.08, 0.1),
    "heavy": BodyShape(0.3, 1.0),
}
"""Body shapes: ``box`` fills its box; ``car`` (sedan, hatchback) and ``van``
(minivan) have a cabin on a lower body, with typical proportions (beltline at
0.6 and 0.5 of the height, greenhouse over 55 % and 75 % of the length);
``heavy`` (trucks, buses) is a box above a 0.3 m gap."""

PAINT_COLOURS = (
    ("white", 0.38, 0.60),
    ("black", 0.19, 0.05),
    ("grey", 0.15, 0.25),
    ("silver", 0.09, 0.57),
    ("other", 0.19, 0.35),
)
"""(colour, share of vehicles, reflectivity at 905 nm) of vehicle paint.

Shares: Axalta's Global Automotive Color Popularity Report 2020 (white 38 %,
black 19 %, grey 15 %, silver 9 %; the remaining 19 % blue, red and others).
Reflectivities: the solar reflectances Levinson et al. measured on car shells
("Potential benefits of solar reflective car shells", Applied Energy 88,
2011: black 0.05, silver 0.57, white or silver about 0.6, a typical coloured
shell 0.35; grey taken between black and silver, 0.25). The solar
reflectance includes the clear coat's specular 4 %, which an off-normal
sensor does not see; KITTI's dark car at 13.5 m (frame 000003: two thirds of
its points read zero intensity) still returns from its whole silhouette,
which a diffuse 0.01 would not, so the totals are used. Black paint's carbon
pigment absorbs the near infrared: black cars thin out first."""


def paint_reflectivity(rng: np.random.Generator, n: int) -> np.ndarray:
    """Diffuse 905 nm reflectivity of ``n`` vehicles' paint, drawn by :data:`PAINT_COLOURS`."""
    share = np.array([c[1] for c in PAINT_COLOURS])
    value = np.array([c[2] for c in PAINT_COLOURS])
    return value[rng.choice(len(PAINT_COLOURS), size=n, p=share / share.sum())]


SHAPE_OF_CLASS = {"car": "car", "van": "van", "truck": "heavy", "bus": "heavy"}
"""Body shape of each traffic vehicle class (:data:`sim.traffic.VEHICLE_CLASSES`)."""


@dataclass(frozen=True)
class VehicleBox:
    """One vehicle for the scene: an upright box in the world frame, and its body shape."""

    object_id: int
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    reflectivity: float
    shape: str = "box"

    def __post_init__(self):
        if self.shape not in BODY_SHAPES:
            raise InputError(f"shape: unknown {self.shape!r}; valid: {', '.join(BODY_SHAPES)}")

    def parts(self) -> list[tuple]:
        """The body's boxes as (center (3,), half sizes (3,), yaw) in the world frame."""
        return body_parts(
            (self.x_m, self.y_m),
            (self.length_m, self.width_m, self.height_m),
            self.yaw_rad,
            BODY_SHAPES[self.shape],
        )


def body_parts(center_xy, size, yaw_rad: float, shape: BodyShape) -> list[tuple]:
    """Boxes of a vehicle body standing on z = 0, as (center (3,), half sizes (3,), yaw).

    Parameters
    ----------
    center_xy : (float, float)
        Centre of the vehicle's box on the ground, metres.
    size : (float, float, float)
        Length, width and height of its box, metres.
    yaw_rad : float
    shape : BodyShape
    """
    length, width, height = size
    bottom = min(shape.clearance_m, 0.25 * height)
    belt = shape.beltline * height
    # (shift along the heading, half sizes, centre height) of each part
    parts = [(0.0, (length / 2, width / 2, (belt - bottom) / 2), (belt + bottom) / 2)]
    if shape.beltline < 1.0:
        cabin_width = max(width - 2 * shape.cabin_inset_m, 0.5 * width)
        half = (shape.cabin_length * length / 2, cabin_width / 2, (height - belt) / 2)
        parts.append((shape.cabin_shift * length, half, (height + belt) / 2))
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return [
        ((center_xy[0] + c * shift, center_xy[1] + s * shift, z), half, yaw_rad)
        for shift, half, z in parts
    ]


@dataclass(frozen=True)
class Scene:
    """Primitives in the world frame plus what each tag means.

    Attributes
    ----------
    primitives : Primitives
    tag_object_id : ndarray of int32, shape (n_tags,)
    tag_source : ndarray of uint8, shape (n_tags,)
        ``Source.NONE`` marks occluders that return nothing (the ego's body).
    tag_reflectivity : ndarray, shape (n_tags,)
        Reflectivity of every tag but the ground, whose reflectivity depends
        on the hit point (:meth:`ground_reflectivity`).
    road : RoadGeometry
    config : SceneConfig
    """

    primitives: Primitives
    tag_object_id: np.ndarray
    tag_source: np.ndarray
    tag_reflectivity: np.ndarray
    road: RoadGeometry
    config: SceneConfig = field(default_factory=SceneConfig)

    def ground_reflectivity(self, x_m, y_m) -> np.ndarray:
        """Reflectivity of the ground at world points (lane paint, asphalt, shoulder)."""
        x, y = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
        cfg, road = self.config, self.road
        on_road = (y >= road.y_min_m) & (y <= road.y_max_m)
        rho = np.where(on_road, cfg.asphalt_reflectivity, cfg.shoulder_reflectivity)
        on_stripe = np.mod(x - road.start_x_m, STRIPE_PERIOD_M) < STRIPE_LENGTH_M
        for by, kind in zip(road.boundary_y_m, road.boundary_line_types, strict=True):
            if kind == "none":
                continue
            line = np.abs(y - by) <= MARKING_WIDTH_M / 2
            if kind == "striped":
                line &= on_stripe
            rho = np.where(line, cfg.marking_reflectivity, rho)
        return rho


@dataclass(frozen=True)
class StaticScene:
    """The part of the scene that does not move: the road and its furniture's layout.

    The furniture (guardrails, poles, signs) is placed per frame inside the
    frame's window (:func:`furniture`), so an endless road costs no more
    than a short one.
    """

    road: RoadGeometry
    config: SceneConfig


def build_static(road: RoadGeometry, config: SceneConfig = SceneConfig()) -> StaticScene:
    """The static scene of ``road`` (finite, or endless with ``length_m = inf``)."""
    return StaticScene(road, config)


def furniture(static: StaticScene, x_min_m: float, x_max_m: float) -> tuple[list, list]:
    """Guardrails along both road edges, poles along the shoulders, signs on some poles.

    Only what reaches into ``[x_min_m, x_max_m]`` (clipped to the road):
    guardrails as one box per edge over that stretch, poles every
    ``pole_spacing_m`` from the road's start, a sign on every n-th right pole
    (n = sign_spacing_m / pole_spacing_m), so every window of a road shows
    the same furniture where they overlap.

    Returns
    -------
    boxes : list of (center, half, yaw, reflectivity)
    cylinders : list of (center_xy, (z0, z1), radius, reflectivity)
    """
    road, config = static.road, static.config
    right, left = road.y_min_m, road.y_max_m
    lo, hi = max(x_min_m, road.start_x_m), min(x_max_m, road.end_x_m)
    boxes, cylinders = [], []
    if hi <= lo:
        return boxes, cylinders
    if config.guardrail:
        h = config.guardrail_height_m
        for edge, side in ((right, -1.0), (left, 1.0)):
            y = edge + side * config.guardrail_offset_m
            # A W-beam rail: a thin plate from 0.45 m to its top height on posts.
            boxes.append(
                (
                    ((lo + hi) / 2, y, h - 0.15),
                    ((hi - lo) / 2, 0.05, 0.15),
                    0.0,
                    config.guardrail_reflectivity,
                )
            )
    spacing = config.pole_spacing_m
    first = math.ceil((lo - config.pole_radius_m - road.start_x_m) / spacing)
    last = math.floor((hi + config.pole_radius_m - road.start_x_m) / spacing)
    poles = [
        k for k in range(max(first, 0), last + 1) if road.start_x_m + k * spacing < road.end_x_m
    ]
    for edge, side in ((right, -1.0), (left, 1.0)):
        y = edge + side * (config.shoulder_m - 0.5)
        for k in poles:
            cylinders.append(
                (
                    (road.start_x_m + k * spacing, y),
                    (0.0, config.pole_height_m),
                    config.pole_radius_m,
                    config.pole_reflectivity,
                )
            )
    # Traffic signs: retroreflective boards facing the traffic on every n-th right pole.
    sign_y = right - (config.shoulder_m - 0.5)
    every = max(1, round(config.sign_spacing_m / spacing))
    for k in poles:
        if k % every == 0:
            x = road.start_x_m + k * spacing
            boxes.append(((x - 0.15, sign_y, 3.2), (0.03, 0.9, 0.6), 0.0, config.sign_reflectivity))
    return boxes, cylinders


def assemble(
    static: StaticScene,
    vehicles: list[VehicleBox],
    ego: VehicleBox | None = None,
    window: tuple[float, float] | None = None,
) -> Scene:
    """The full scene of one frame.

    Parameters
    ----------
    static : StaticScene
    vehicles : list of VehicleBox
        Other vehicles; their object ids become the ids reported for hits.
    ego : VehicleBox, optional
        The carrying vehicle's body: occludes, returns nothing.
    window : (x_min, x_max), optional
        Place the roadside furniture reaching into this x range only (the
        sensors' reach), so a long road does not cost hundreds of poles per
        sweep; required on an endless road. Without it, the whole road.
    """
    boxes, cylinders, ids, sources, rho = [], [], [-1], [Source.GROUND], [0.0]

    def add(kind, geometry, object_id, source, reflectivity):
        tag = len(ids)
        kind.append((*geometry, tag))
        ids.append(object_id)
        sources.append(source)
        rho.append(reflectivity)

    road = static.road
    if window is None and road.endless:
        raise InputError("window: an endless road needs the x range to build the scene for")
    lo, hi = (road.start_x_m, road.end_x_m) if window is None else window
    static_boxes, static_cylinders = furniture(static, lo, hi)
    for center, half, yaw, r in static_boxes:
        add(boxes, (center, half, yaw), -1, Source.STRUCTURE, r)
    for center, z, radius, r in static_cylinders:
        add(cylinders, (center, z, radius), -1, Source.STRUCTURE, r)
    for v in vehicles:
        for part in v.parts():
            add(boxes, part, v.object_id, Source.VEHICLE, v.reflectivity)
    if ego is not None:
        for part in ego.parts():
            add(boxes, part, ego.object_id, Source.NONE, 0.0)
    prims = Primitives.build(0.0, GROUND_TAG, boxes, cylinders)
    return Scene(
        prims,
        np.array(ids, np.int32),
        np.array(sources, np.uint8),
        np.array(rho, np.float64),
        static.road,
        static.config,
    )


def isolate(prims: Primitives, tag_object_id: np.ndarray, object_id: int) -> Primitives:
    """Only the primitives of one object (no ground), tags unchanged, in the frame of ``prims``.

    Parameters
    ----------
    prims : Primitives
        A scene's primitives (in any frame, e.g. a sensor's).
    tag_object_id : ndarray of int32, shape (tags,)
        The scene's object id of each tag (:attr:`Scene.tag_object_id`).
    object_id : int
    """
    keep_box = tag_object_id[prims.box_tag] == object_id
    keep_cyl = tag_object_id[prims.cyl_tag] == object_id
    return Primitives(
        None,
        prims.ground_tag,
        prims.box_center[keep_box],
        prims.box_half[keep_box],
        prims.box_yaw[keep_box],
        prims.box_tag[keep_box],
        prims.cyl_center[keep_cyl],
        prims.cyl_z[keep_cyl],
        prims.cyl_radius[keep_cyl],
        prims.cyl_tag[keep_cyl],
    )
