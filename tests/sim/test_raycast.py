"""Raycasting: closed forms, backend agreement, culling edge cases, normals, bad input."""

import logging
import sys

import numpy as np
import pytest

from adathresh.types import InputError, MissingDependency
from sim import compiled
from sim.lidar import SensorModel, hdl32e, vlp32c
from sim.raycast import (
    NO_HIT,
    Primitives,
    TriangleMesh,
    cast_rays,
    cast_sweep,
    culled,
    embree,
    reference,
    surface_normals,
)

BACKENDS = ["numba", "numpy", "embree"]

#: Without numba the compiled sweep is the numpy reference: comparing the two checks nothing.
requires_numba = pytest.mark.skipif(
    compiled.numba is None,
    reason="numba is not installed: the compiled sweep would be the numpy reference itself",
)
GROUND_TAG, BOX_TAG, CYL_TAG = 0, 1, 2


def random_scene(rng, n_boxes=50, n_cylinders=20, ground_z=-1.9) -> Primitives:
    """Ground, upright yawed boxes (some floating, some buried) and poles around the sensor."""
    boxes = [
        (
            (*rng.uniform(-60, 60, 2), rng.uniform(-1.5, 2.0)),
            rng.uniform(0.3, 3.0, 3),
            rng.uniform(-np.pi, np.pi),
            10 + i,
        )
        for i in range(n_boxes)
    ]
    cylinders = [
        (
            rng.uniform(-60, 60, 2),
            np.sort(rng.uniform(-2.5, 4.0, 2)),
            rng.uniform(0.05, 1.0),
            100 + i,
        )
        for i in range(n_cylinders)
    ]
    return Primitives.build(ground_z, GROUND_TAG, boxes, cylinders)


def assert_same_sweep(a, b, atol=1e-6):
    (range_a, tag_a), (range_b, tag_b) = a, b
    np.testing.assert_array_equal(tag_a, tag_b)
    np.testing.assert_array_equal(np.isinf(range_a), np.isinf(range_b))
    hit = np.isfinite(range_b)
    np.testing.assert_allclose(range_a[hit], range_b[hit], rtol=0, atol=atol)


def range_to_plane_below(depth, el_rad):
    """Range along rays of elevation ``el_rad`` to a plane ``depth`` below: inf upwards."""
    down = el_rad < 0
    return np.where(down, depth / np.sin(-np.where(down, el_rad, -1.0)), np.inf)


def hit_points(sensor, range_m):
    with np.errstate(invalid="ignore"):  # 0 * inf on the misses
        return reference.sweep_directions(sensor) * range_m[..., None]


# -- closed forms -------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("height", [1.9, 3.3])
def test_ground_range_is_height_over_sine_of_depression(backend, height):
    sensor = hdl32e()
    range_m, tag = cast_sweep(Primitives.build(ground_z=-height), sensor, backend)
    expected = range_to_plane_below(height, np.radians(sensor.elevation_deg))
    expected[expected > sensor.max_range_m] = np.inf
    expected = np.broadcast_to(expected[:, None], range_m.shape)
    atol = 1e-4 if backend == "embree" else 1e-9  # Embree works in float32
    np.testing.assert_array_equal(np.isinf(range_m), np.isinf(expected))
    np.testing.assert_allclose(
        range_m[np.isfinite(expected)], expected[np.isfinite(expected)], atol=atol
    )
    np.testing.assert_array_equal(tag == GROUND_TAG, np.isfinite(expected))
    assert np.all(tag[np.isinf(expected)] == NO_HIT)


@pytest.mark.parametrize("backend", BACKENDS)
def test_box_face_range_is_distance_over_direction_cosines(backend):
    sensor, distance = hdl32e(), 15.0
    half = np.array([1.0, 4.0, 2.0])
    box = Primitives.build(boxes=[((distance + half[0], 0.0, 0.0), half, 0.0, BOX_TAG)])
    range_m, tag = cast_sweep(box, sensor, backend)
    el = np.radians(sensor.elevation_deg)[:, None]
    az = np.radians(sensor.ray_azimuth_deg())
    on_plane = distance / (np.cos(el) * np.cos(az))
    with np.errstate(invalid="ignore"):
        y, z = on_plane * np.cos(el) * np.sin(az), on_plane * np.sin(el)
    front = (np.cos(az) > 0) & (np.abs(y) < half[1] - 1e-6) & (np.abs(z) < half[2] - 1e-6)
    assert front.sum() > 500
    assert np.all(tag[front] == BOX_TAG)
    atol = 1e-4 if backend == "embree" else 1e-9
    np.testing.assert_allclose(range_m[front], on_plane[front], rtol=0, atol=atol)
    # Rays that miss the face's rectangle by a margin miss the box entirely (it has no
    # other face turned towards the sensor).
    outside = (np.abs(y) > half[1] + 1e-6) | (np.abs(z) > half[2] + 1e-6) | (np.cos(az) <= 0)
    assert np.all(tag[outside] == NO_HIT)


@pytest.mark.parametrize("distance, radius", [(10.0, 0.5), (40.0, 0.05)])
def test_cylinder_on_axis_ray_range_is_distance_minus_radius(distance, radius):
    pole = Primitives.build(cylinders=[((distance, 0.0), (-2.0, 2.0), radius, CYL_TAG)])
    t, tag = cast_rays(pole, [[1.0, 0.0, 0.0]])
    assert tag[0] == CYL_TAG and t[0] == pytest.approx(distance - radius, abs=1e-12)
    # The same ray in a sweep: hdl32e has a 0 deg beam and a column at azimuth 0.
    sensor = hdl32e()
    beam = int(np.flatnonzero(sensor.elevation_deg == 0.0)[0])
    column = int(np.flatnonzero(sensor.column_azimuth_deg() == 0.0)[0])
    for backend in ("numba", "numpy"):
        range_m, tags = cast_sweep(pole, sensor, backend)
        assert tags[beam, column] == CYL_TAG
        assert range_m[beam, column] == pytest.approx(distance - radius, abs=1e-12)


def test_cylinder_caps_are_hit_from_above_and_below():
    # A tank below the sensor whose footprint contains the sensor's axis, and a disc above.
    tank = Primitives.build(cylinders=[((0.5, 0.0), (-4.0, -1.2), 3.0, CYL_TAG)])
    t, tag = cast_rays(tank, [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(tag, [CYL_TAG, NO_HIT])
    assert t[0] == pytest.approx(1.2, abs=1e-12)
    roof = Primitives.build(cylinders=[((0.0, 0.0), (2.0, 2.1), 1.0, CYL_TAG)])
    t, tag = cast_rays(roof, [[0.0, 0.0, 1.0]])
    assert tag[0] == CYL_TAG and t[0] == pytest.approx(2.0, abs=1e-12)
    sensor = hdl32e()
    range_m, tags = cast_sweep(tank, sensor, "numba")
    el = np.radians(sensor.elevation_deg)[:, None]
    az = np.radians(sensor.ray_azimuth_deg())
    on_cap = np.broadcast_to(range_to_plane_below(1.2, el), az.shape)
    rho = np.where(np.isfinite(on_cap), on_cap * np.cos(el), 1e9)  # horizontal distance
    inside = np.hypot(rho * np.cos(az) - 0.5, rho * np.sin(az)) < 3.0 - 1e-6
    assert inside.sum() > 1000
    assert np.all(tags[inside] == CYL_TAG)
    np.testing.assert_allclose(range_m[inside], on_cap[inside], rtol=1e-12)
    assert_same_sweep((range_m, tags), reference.cast_sweep(tank, sensor))


def test_sensor_inside_a_box_sees_its_walls():
    room = Primitives.build(boxes=[((0.0, 0.0, 0.0), (5.0, 3.0, 2.0), 0.0, BOX_TAG)])
    t, tag = cast_rays(room, [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(tag, BOX_TAG)
    np.testing.assert_allclose(t, [5.0, 3.0, 2.0])


def test_nearer_primitive_occludes_and_exact_ties_go_to_the_earlier():
    # A box standing on the ground: a ray through its bottom front edge meets both at
    # the same t; the ground comes first in the tie-break order.
    prims = Primitives.build(
        ground_z=-1.0,
        ground_tag=GROUND_TAG,
        boxes=[((11.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.0, BOX_TAG), ((30.0, 0, 0), (1, 5, 5), 0, 7)],
    )
    edge = np.array([10.0, 0.0, -1.0]) / np.hypot(10.0, 1.0)
    t, tag = cast_rays(prims, [edge, [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(tag, [GROUND_TAG, BOX_TAG])
    np.testing.assert_allclose(t, [np.hypot(10.0, 1.0), 10.0])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_coincident_primitives_tie_to_the_first_in_order(backend):
    box = ((8.0, 2.0, 0.0), (1.0, 1.5, 1.0), 0.3)
    pole = ((-6.0, -3.0), (-1.0, 2.0), 0.4)
    prims = Primitives.build(
        boxes=[(*box, 5), (*box, 4)],
        cylinders=[(*pole, 9), (*pole, 8), ((-6.0, -3.0), (-1, 2), 0.2, 7)],
    )
    _, tag = cast_sweep(prims, vlp32c(), backend)
    assert (tag == 5).sum() > 100 and (tag == 9).sum() > 100
    assert not np.isin(tag, [4, 7, 8]).any()


# -- backends agree --------------------------------------------------------------------------


@requires_numba
@pytest.mark.parametrize("sensor", [hdl32e(), vlp32c()], ids=lambda s: s.name)
@pytest.mark.parametrize("seed", [0, 1])
def test_numba_equals_numpy_on_random_scenes(sensor, seed):
    prims = random_scene(np.random.default_rng(seed))
    fast = culled.cast_sweep(prims, sensor)
    exact = reference.cast_sweep(prims, sensor)
    assert_same_sweep(fast, exact, atol=1e-6)
    # Same formulas on the same directions: in practice the ranges are bit-identical.
    np.testing.assert_array_equal(fast[0], exact[0])
    tags_hit = np.unique(exact[1])
    assert len(tags_hit) > 40  # the scene is seen, not mostly culled away


@pytest.mark.parametrize("sensor", [hdl32e(), vlp32c()], ids=lambda s: s.name)
@pytest.mark.parametrize("seed", [0, 1])
def test_embree_equals_numpy_on_boxes_and_ground(sensor, seed):
    prims = random_scene(np.random.default_rng(seed), n_cylinders=0)
    # Zero tag differences on these scenes: a float32 edge decision would need a ray
    # within ~1e-7 rad of a box edge, which no ray of these fixed seeds is.
    assert_same_sweep(embree.cast_sweep(prims, sensor), reference.cast_sweep(prims, sensor), 1e-3)


@pytest.mark.parametrize("segments", [16, 64])
def test_embree_cylinder_error_is_bounded_by_the_inscribed_polygon(segments):
    sensor = vlp32c()
    prims = random_scene(np.random.default_rng(3), n_boxes=0, n_cylinders=40)
    range_e, tag_e = embree.cast_sweep(prims, sensor, cylinder_segments=segments)
    range_r, tag_r = reference.cast_sweep(prims, sensor)
    on_cylinder = tag_r >= 100
    assert on_cylinder.sum() > 1000
    # Ground and cylinder rays only: disagreements are confined to cylinder silhouettes.
    differ = tag_e != tag_r
    assert np.all((tag_e[differ] >= 100) | (tag_r[differ] >= 100))
    assert differ.sum() < 0.05 * on_cylinder.sum()
    # A side hit on the inscribed polygon lies between the radii r cos(pi/n) and r, so
    # along a ray passing b from the axis it is at most sqrt(r^2 - b^2) -
    # sqrt(r^2 cos^2(pi/n) - b^2) farther (horizontally) than the true hit.
    same = on_cylinder & ~differ
    idx = tag_r[same] - 100
    dirs = reference.sweep_directions(sensor)[same]
    horizontal = np.hypot(dirs[:, 0], dirs[:, 1])
    u = dirs[:, :2] / horizontal[:, None]
    center = prims.cyl_center[idx]
    b = np.abs(u[:, 0] * center[:, 1] - u[:, 1] * center[:, 0])
    r = prims.cyl_radius[idx]
    r_in = r * np.cos(np.pi / segments)
    bound = (np.sqrt(r**2 - b**2) - np.sqrt(np.maximum(r_in**2 - b**2, 0))) / horizontal
    error = range_e[same] - range_r[same]
    assert np.all(error <= bound + 1e-4)
    assert np.all(error >= -1e-4)  # the polygon is inside the cylinder: never nearer
    sagitta = prims.cyl_radius.max() * (1 - np.cos(np.pi / segments))
    assert np.median(np.abs(error)) < sagitta


def test_triangulated_primitives_through_the_reference_match_the_analytic_ones():
    prims = random_scene(np.random.default_rng(4), n_boxes=8, n_cylinders=0, ground_z=None)
    sensor = vlp32c()
    dirs = reference.sweep_directions(sensor)[:, ::7].reshape(-1, 3)
    meshes = embree.triangulate(prims)
    assert [m.tag for m in meshes] == list(prims.box_tag)
    t_mesh, tag_mesh = cast_rays(Primitives.build(), dirs, meshes=meshes)
    t_box, tag_box = cast_rays(prims, dirs)
    np.testing.assert_array_equal(tag_mesh, tag_box)
    hit = np.isfinite(t_box)
    assert hit.sum() > 100
    np.testing.assert_allclose(t_mesh[hit], t_box[hit], rtol=1e-12)


def test_triangulation_is_closed_and_outward():
    prims = Primitives.build(
        ground_z=-2.0,
        boxes=[((3.0, 1.0, 0.5), (2.0, 1.0, 0.75), 0.4, 5)],
        cylinders=[((-4.0, 2.0), (-1.0, 2.0), 0.5, 6)],
    )
    n = 24
    ground, box, cylinder = embree.triangulate(prims, cylinder_segments=n, ground_radius_m=50)

    def signed_volume(mesh):
        a, b, c = np.moveaxis(mesh.triangles, 1, 0)
        return np.einsum("fk,fk->", a, np.cross(b, c)) / 6

    assert len(box.faces) == 12 and signed_volume(box) == pytest.approx(8 * 2.0 * 1.0 * 0.75)
    polygon_area = n / 2 * 0.5**2 * np.sin(2 * np.pi / n)
    assert len(cylinder.faces) == 4 * n
    assert signed_volume(cylinder) == pytest.approx(polygon_area * 3.0)
    # The ground triangle faces up and covers the disc of the requested radius.
    a, b, c = ground.triangles[0]
    assert np.cross(b - a, c - a)[2] > 0 and np.all(ground.vertices[:, 2] == -2.0)
    corners = ground.triangles[0]
    starts = np.roll(corners, 1, axis=0)
    edge_normals = np.cross(corners - starts, [0.0, 0.0, 1.0])
    edge_distance = np.einsum("ik,ik->i", starts, edge_normals) / np.linalg.norm(
        edge_normals, axis=1
    )
    np.testing.assert_allclose(np.abs(edge_distance), 50.0)


def test_embree_casts_arbitrary_meshes_like_the_reference():
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.5)
    sphere.apply_translation([12.0, -3.0, 0.5])
    mesh = TriangleMesh.from_trimesh(sphere, 42)
    prims = Primitives.build(ground_z=-1.9, boxes=[((12.0, 3.0, 0.0), (1, 1, 1), 0.2, BOX_TAG)])
    sensor = hdl32e()
    # The reference on the rays around the objects only (it tests every triangle).
    az = sensor.ray_azimuth_deg()
    near = (np.abs(az) < 25).ravel()
    dirs = reference.sweep_directions(sensor).reshape(-1, 3)[near]
    t_r, tag_r = cast_rays(prims, dirs, meshes=[mesh], max_range_m=sensor.max_range_m)
    range_e, tag_e = cast_sweep(prims, sensor, "auto", meshes=[mesh])
    np.testing.assert_array_equal(tag_e.ravel()[near], tag_r)
    assert (tag_r == 42).sum() > 100
    hit = np.isfinite(t_r)
    np.testing.assert_allclose(range_e.ravel()[near][hit], t_r[hit], atol=1e-3)
    scene = embree.EmbreeScene([mesh])
    t, tag = scene.cast(dirs)
    np.testing.assert_array_equal(tag == 42, tag_r == 42)


# -- culling edge cases (numba against the reference) ----------------------------------------


@requires_numba
def test_box_straddling_the_back_azimuth_seam():
    sensor = vlp32c()
    prims = Primitives.build(
        ground_z=-1.9, boxes=[((-12.0, 0.0, 0.0), (1.0, 3.0, 1.5), 0.1, BOX_TAG)]
    )
    range_m, tag = culled.cast_sweep(prims, sensor)
    assert_same_sweep((range_m, tag), reference.cast_sweep(prims, sensor))
    box_columns = np.flatnonzero((tag == BOX_TAG).any(axis=0))
    assert box_columns.min() == 0 and box_columns.max() == sensor.n_azimuth - 1


@requires_numba
def test_box_whose_footprint_contains_the_sensor_axis():
    # The sensor 0.4 m above a roof, like a LiDAR on its vehicle.
    sensor = hdl32e()
    roof = Primitives.build(
        ground_z=-1.9, boxes=[((-0.9, 0.0, -1.15), (2.25, 0.9, 0.75), 0.05, BOX_TAG)]
    )
    range_m, tag = culled.cast_sweep(roof, sensor)
    assert_same_sweep((range_m, tag), reference.cast_sweep(roof, sensor))
    steepest = int(np.argmin(sensor.elevation_deg))
    # Every column of the steepest beam lands on the roof (0.4 / tan(30.67 deg) = 0.67 m).
    assert np.all(tag[steepest] == BOX_TAG)
    np.testing.assert_allclose(range_m[steepest], 0.4 / np.sin(np.radians(30.67)))


@requires_numba
def test_boxes_beyond_and_across_max_range():
    sensor = hdl32e()
    prims = Primitives.build(
        boxes=[
            ((150.0, 0.0, 0.0), (2.0, 10.0, 5.0), 0.0, 1),  # entirely beyond 100 m
            ((0.0, 101.0, 0.0), (30.0, 2.0, 20.0), 0.0, 2),  # partly within range
        ]
    )
    range_m, tag = culled.cast_sweep(prims, sensor)
    assert_same_sweep((range_m, tag), reference.cast_sweep(prims, sensor))
    assert not np.any(tag == 1)
    assert np.any(tag == 2) and range_m[tag == 2].max() <= sensor.max_range_m
    far_part = (tag == NO_HIT) & (np.abs(sensor.ray_azimuth_deg() - 90) < 5)
    assert far_part.any()  # rays that reach the box beyond 100 m report no return


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_scene_returns_nothing(backend):
    sensor = vlp32c()
    range_m, tag = cast_sweep(Primitives.build(), sensor, backend)
    assert range_m.shape == tag.shape == (sensor.n_beams, sensor.n_azimuth)
    assert range_m.dtype == np.float64 and tag.dtype == np.int32
    assert np.all(np.isinf(range_m)) and np.all(tag == NO_HIT)


@requires_numba
def test_thin_poles_on_offset_lasers_at_column_azimuths():
    """A 1 cm pole exactly on one ray's azimuth (and one tangent to a ray) for lasers
    with the largest offsets, including across the azimuth seam."""
    sensor = vlp32c()
    az = sensor.ray_azimuth_deg()
    el = sensor.elevation_deg
    picks = []
    for offset, column in [(4.2, 600), (-4.2, 0), (4.2, sensor.n_azimuth - 1), (-1.4, 1)]:
        beam = int(np.flatnonzero(sensor.azimuth_offset_deg == offset)[0])
        picks.append((beam, column))
    distance, radius = 20.0, 0.01
    cylinders = []
    for i, (beam, column) in enumerate(picks):
        centre = np.radians(az[beam, column])
        if i % 2:  # tangent: the ray grazes the pole's edge
            centre += np.arcsin(radius / distance)
        z = distance * np.tan(np.radians(el[beam]))
        cylinders.append(
            (
                distance * np.array([np.cos(centre), np.sin(centre)]),
                (z - 0.5, z + 0.5),
                radius,
                10 + i,
            )
        )
    prims = Primitives.build(cylinders=cylinders)
    range_m, tag = culled.cast_sweep(prims, sensor)
    assert_same_sweep((range_m, tag), reference.cast_sweep(prims, sensor))
    beam, column = picks[0]
    assert tag[beam, column] == 10
    assert range_m[beam, column] == pytest.approx(
        (distance - radius) / np.cos(np.radians(el[beam])), abs=1e-3
    )
    assert tag[picks[2]] == 12  # across the seam


def test_rig_sweeps_in_sensor_frames_match_world_frame_rays():
    from sim.lidar import van_4x32

    rig = van_4x32()
    world = random_scene(np.random.default_rng(5), n_boxes=20, n_cylinders=10, ground_z=0.0)
    for sensor, pose in zip(rig.sensors, rig.poses, strict=True):
        range_m, tag = cast_sweep(world.transformed(np.linalg.inv(pose)), sensor)
        dirs = reference.sweep_directions(sensor).reshape(-1, 3) @ pose[:3, :3].T
        t, tag_world = cast_rays(world, dirs, pose[:3, 3], max_range_m=sensor.max_range_m)
        np.testing.assert_array_equal(tag.ravel(), tag_world)
        hit = np.isfinite(t)
        np.testing.assert_allclose(range_m.ravel()[hit], t[hit], rtol=0, atol=1e-9)


def test_transformed_geometry_is_the_moved_scene_frozen_and_only_level_motions_pass():
    world = random_scene(np.random.default_rng(6), n_boxes=5, n_cylinders=3)
    c, s = np.cos(0.3), np.sin(0.3)
    t = np.array([[c, -s, 0, 4.0], [s, c, 0, -2.0], [0, 0, 1, 1.5], [0, 0, 0, 1.0]])
    moved = world.transformed(t)
    rebuilt = Primitives(  # the same geometry through the validating constructor
        world.ground_z + 1.5,
        world.ground_tag,
        world.box_center @ t[:3, :3].T + t[:3, 3],
        world.box_half,
        world.box_yaw + 0.3,
        world.box_tag,
        world.cyl_center @ t[:2, :2].T + t[:2, 3],
        world.cyl_z + 1.5,
        world.cyl_radius,
        world.cyl_tag,
    )
    for name in ("box_center", "box_half", "box_yaw", "cyl_center", "cyl_z", "cyl_radius"):
        np.testing.assert_allclose(getattr(moved, name), getattr(rebuilt, name), atol=1e-12)
        assert not getattr(moved, name).flags.writeable, name
    assert moved.ground_z == pytest.approx(rebuilt.ground_z)
    tilted = np.eye(4)
    tilted[:3, :3] = [[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]]
    broken = t.copy()
    broken[0, 3] = np.nan
    for bad in (tilted, broken, np.eye(3)):
        with pytest.raises(InputError, match="world_to_frame"):
            world.transformed(bad)


# -- surface normals -----------------------------------------------------------------------


def test_normals_of_each_primitive_type():
    yaw = np.radians(30.0)
    prims = Primitives.build(
        ground_z=-1.9,
        ground_tag=GROUND_TAG,
        boxes=[((10.0, 0.0, 0.0), (1.0, 1.0, 1.0), yaw, BOX_TAG)],
        cylinders=[((0.0, 10.0), (-1.9, 1.0), 0.5, CYL_TAG)],
    )
    points = np.array(
        [
            [5.0, -5.0, -1.9],  # ground
            [10.0 - np.cos(yaw), -np.sin(yaw), 0.2],  # box face -x (box frame)
            [10.0 + np.sin(yaw), -np.cos(yaw), 0.0],  # box face -y
            [10.0, 0.0, 1.0],  # box top
            [0.0, 9.5, 0.0],  # cylinder side, facing the origin
            [0.5 * np.cos(0.3), 10.0 + 0.5 * np.sin(0.3), 0.5],  # cylinder side
            [0.1, 10.1, 1.0],  # cylinder top cap
            [0.0, 0.0, 0.0],  # a miss
        ]
    )
    tags = [GROUND_TAG, BOX_TAG, BOX_TAG, BOX_TAG, CYL_TAG, CYL_TAG, CYL_TAG, NO_HIT]
    expected = [
        [0, 0, 1],
        [-np.cos(yaw), -np.sin(yaw), 0],
        [np.sin(yaw), -np.cos(yaw), 0],
        [0, 0, 1],
        [0, -1, 0],
        [np.cos(0.3), np.sin(0.3), 0],
        [0, 0, 1],
        [0, 0, 0],
    ]
    np.testing.assert_allclose(surface_normals(prims, tags, points), expected, atol=1e-12)


def test_normals_of_a_sweep_are_unit_and_face_the_sensor():
    sensor = hdl32e()
    prims = random_scene(np.random.default_rng(6))
    range_m, tag = cast_sweep(prims, sensor)
    hit = tag != NO_HIT
    normals = surface_normals(prims, tag.ravel(), hit_points(sensor, range_m).reshape(-1, 3))
    normals = normals.reshape(range_m.shape + (3,))
    np.testing.assert_allclose(np.linalg.norm(normals[hit], axis=1), 1.0, atol=1e-12)
    assert np.all(normals[~hit] == 0)
    cos_incidence = -np.einsum("ijk,ijk->ij", normals, reference.sweep_directions(sensor))
    assert np.all(cos_incidence[hit] >= 0)  # the sensor is outside every primitive
    assert np.median(cos_incidence[hit]) > 0.05


def test_normals_with_a_shared_tag_pick_the_primitive_the_point_is_on():
    prims = Primitives.build(
        boxes=[((5.0, 0.0, 0.0), (1, 1, 1), 0.0, 3), ((0.0, 5.0, 0.0), (1, 1, 1), 0.0, 3)]
    )
    normals = surface_normals(prims, [3, 3], [[4.0, 0.0, 0.0], [0.0, 4.0, 0.3]])
    np.testing.assert_allclose(normals, [[-1, 0, 0], [0, -1, 0]])


# -- bad input and missing dependencies ------------------------------------------------------


def test_unknown_backend_lists_the_valid_names():
    with pytest.raises(InputError, match="auto, numba, numpy, embree"):
        cast_sweep(Primitives.build(), hdl32e(), backend="optix")


def test_bad_inputs_are_rejected_with_named_fields():
    prims = Primitives.build(ground_z=0.0)
    mesh = TriangleMesh(np.eye(3), [[0, 1, 2]], 5)
    with pytest.raises(InputError, match="numba backend"):
        cast_sweep(prims, hdl32e(), "numba", meshes=[mesh])
    with pytest.raises(InputError, match="directions"):
        cast_rays(prims, np.zeros((4, 2)))
    with pytest.raises(InputError, match="directions"):
        cast_rays(prims, [[np.nan, 0.0, 1.0]])
    with pytest.raises(InputError, match="sensor"):
        cast_sweep(prims, "hdl32e")
    with pytest.raises(InputError, match="prims"):
        culled.cast_sweep({"ground_z": 0.0}, hdl32e())
    with pytest.raises(InputError, match="faces"):
        TriangleMesh(np.eye(3), [[0, 1, 3]], 5)
    with pytest.raises(InputError, match="tag: 9"):
        surface_normals(prims, [9], [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="points"):
        surface_normals(prims, [0], [[0.0, 0.0]])
    with pytest.raises(InputError, match="cylinder_segments"):
        embree.triangulate(prims, cylinder_segments=2)


def test_without_numba_the_sweep_falls_back_to_numpy_and_warns_once(monkeypatch, caplog):
    prims = random_scene(np.random.default_rng(7), n_boxes=5, n_cylinders=3)
    sensor = SensorModel("small", [-10.0, 0.0, 5.0], [0.0, 1.4, -1.4], n_azimuth=90)
    monkeypatch.setattr(compiled, "numba", None)
    monkeypatch.setattr(compiled, "_warned", False)
    with caplog.at_level(logging.WARNING, logger="sim.compiled"):
        first = cast_sweep(prims, sensor)
        cast_sweep(prims, sensor)
    warnings = [r for r in caplog.records if "adathresh[fast]" in r.getMessage()]
    assert len(warnings) == 1
    assert_same_sweep(first, reference.cast_sweep(prims, sensor), atol=0)


def test_without_embreex_the_embree_backend_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "embreex", None)
    with pytest.raises(MissingDependency, match=r"pip install 'adathresh\[fast\]'"):
        cast_sweep(Primitives.build(ground_z=-1.0), hdl32e(), "embree")
