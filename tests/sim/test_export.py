import numpy as np
import pytest

from adathresh.kitti.io import KITTI_CALIB_2011_09_26, objects_to_boxes
from adathresh.types import Boxes3D
from sim.export import ExportConfig, frame_labels, occlusion_level


def test_occlusion_levels():
    np.testing.assert_array_equal(
        occlusion_level([1.0, 0.8, 0.79, 0.4, 0.39, 0.0]), [0, 0, 1, 1, 2, 2]
    )


def _boxes(xs, ys):
    n = len(xs)
    return Boxes3D(
        np.column_stack([xs, ys, np.full(n, -1.0)]), [[4.5, 1.8, 1.5]] * n, np.zeros(n), ["Car"] * n
    )


def test_labels_round_trip_to_lidar_frame_and_follow_kitti_rules():
    boxes = _boxes([20.0, 35.0, -15.0, 30.0], [0.0, -4.0, 0.0, 2.0])
    labels = frame_labels(boxes, hits=[120, 40, 80, 0], visible_fraction=[1.0, 0.5, 1.0, 0.0])
    # the car behind the camera is outside the front view: not labelled
    assert list(labels.type) == ["Car", "Car", "DontCare"]
    back = objects_to_boxes(labels.subset(labels.type == "Car"), KITTI_CALIB_2011_09_26)
    np.testing.assert_allclose(back.centers, boxes.centers[:2], atol=1e-9)
    assert labels.occluded.tolist() == [0, 1, -1]
    dc = labels.subset(labels.type == "DontCare")
    assert dc.dimensions.tolist() == [[-1.0, -1.0, -1.0]] and dc.location[0, 0] == -1000
    assert np.all(labels.bbox[:, 3] > labels.bbox[:, 1])  # real 2D boxes
    # all around: the car behind is labelled too, with an empty 2D box and truncation 1
    around = frame_labels(boxes, [120, 40, 80, 0], [1.0, 0.5, 1.0, 0.0], ExportConfig(fov="360"))
    assert len(around) == 4
    behind = around.subset(np.arange(4) == 2)
    assert behind.truncated[0] == 1.0 and np.all(behind.bbox == 0)


# -- end to end: scan_dataset's files against the simulated scene ---------------------------


def _actor(actor_id, x, y, yaw=0.0, vehicle_class="car", size=(4.5, 1.8, 1.5), speed=20.0):
    from sim.traffic import Actor

    return Actor(actor_id, vehicle_class, x, y, yaw, *size, speed, speed, 0.0, 0, False)


def _export_one_frame(tmp_path, monkeypatch, actors, fov="360"):
    """``scan_dataset`` on one hand-made traffic state; returns labels, points, ids, calib."""
    from adathresh.kitti.io import read_calib, read_labels
    from scenarios.pipeline import Pipeline
    from scenarios.scan import ScanSpec, scan_dataset
    from sim.traffic import TrafficState

    state = TrafficState(0.0, 0, _actor(0, 100.0, -4.0), tuple(actors), False)
    monkeypatch.setattr(Pipeline, "sweeps", lambda self: iter([self.sense(0, state)]))
    out = tmp_path / "scan"
    scan_dataset(ScanSpec(scenario="empty-road", frames=1, seed=1), out, fov=fov)
    labels = read_labels(out / "label_2" / "000000.txt")
    points = np.load(out / "points" / "000000.npz")
    return labels, points, read_calib(out / "calib" / "000000.txt")


def test_exported_boxes_hold_their_objects_points_with_the_right_heading(tmp_path, monkeypatch):
    """Round trip: each label box contains its object's points, which run along rotation_y."""
    yaws = {1: 0.3, 2: -0.35, 3: 0.0}
    actors = [
        _actor(1, 100.0, 2.5, yaws[1]),  # abeam on the left: its side in view
        _actor(2, 100.0, -10.5, yaws[2]),  # abeam on the right
        _actor(3, 125.0, -4.0, yaws[3]),  # ahead in the ego's lane
    ]
    labels, points, calib = _export_one_frame(tmp_path, monkeypatch, actors)
    cars = labels.subset(labels.type == "Car")
    assert len(cars) == 3
    boxes = objects_to_boxes(cars, calib)
    xyz = points["xyz_m"].astype(float)
    for i in range(len(boxes)):
        # the label's box holds the points of the nearest simulated object
        oid = min(
            yaws,
            key=lambda k: np.linalg.norm(
                xyz[points["object_id"] == k].mean(axis=0)[:2] - boxes.centers[i, :2]
            ),
        )
        own = xyz[points["object_id"] == oid]
        assert len(own) > 30
        inside = _inside(own, boxes, i, margin_m=0.1)
        assert inside.mean() > 0.99
        if oid in (1, 2):  # the long side dominates: its direction is the heading
            xy = own[:, :2] - own[:, :2].mean(axis=0)
            direction = np.linalg.eigh(xy.T @ xy)[1][:, -1]
            along = np.arctan2(direction[1], direction[0])
            error = (along - boxes.yaw[i] + np.pi / 2) % np.pi - np.pi / 2
            assert abs(error) < 0.08, (oid, along, boxes.yaw[i])
            assert boxes.yaw[i] == pytest.approx(yaws[oid], abs=0.01)  # label precision


def _inside(points, boxes, i, margin_m):
    rel = points - boxes.centers[i]
    c, s = np.cos(boxes.yaw[i]), np.sin(boxes.yaw[i])
    local = np.column_stack(
        [c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]]
    )
    return np.all(np.abs(local) <= boxes.sizes[i] / 2 + margin_m, axis=1)


def test_an_object_half_hidden_behind_a_truck_is_labelled_occluded(tmp_path, monkeypatch):
    """Occlusion end to end: visible-ray fractions from the scene, not from the labels' defaults."""
    truck = _actor(1, 118.0, -4.0, vehicle_class="truck", size=(12.0, 2.5, 3.8))
    hidden = _actor(2, 150.0, -5.5)  # straddles the truck's shadow: about half hidden
    free = _actor(3, 120.0, 4.0)  # beside it, in the open
    labels, _, _ = _export_one_frame(tmp_path, monkeypatch, [truck, hidden, free], fov="front")
    by_x = dict(zip(labels.location[:, 2].round(), labels.occluded, strict=True))
    levels = [labels.occluded[np.argmin(np.abs(labels.location[:, 2] - d))] for d in (48.0, 18.0)]
    assert levels[0] in (1, 2), by_x  # the car 48 m ahead behind the truck
    assert levels[1] == 0, by_x  # the free car 18 m ahead beside it
