import numpy as np
import pytest

from adathresh.kitti.camera import image_boxes, observation_angle
from adathresh.kitti.io import (
    boxes_to_camera,
    format_labels,
    objects_to_boxes,
    parse_labels,
    read_calib,
    read_labels,
    read_velodyne,
    write_velodyne,
)
from adathresh.types import InputError

GT_LINE = "Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62"


def test_real_kitti_frames_parse(kitti_real):
    obj = read_labels(kitti_real / "label_2" / "000001.txt")
    assert list(obj.type) == ["Truck", "Car", "Cyclist"] + ["DontCare"] * 4
    assert obj.score is None and obj.lines[0].startswith("Truck")
    calib = read_calib(kitti_real / "calib" / "000001.txt")
    assert calib.P2[0, 0] == pytest.approx(721.5377)
    pts = read_velodyne(kitti_real / "velodyne" / "000001.bin")
    assert pts.shape == (120268, 4) and pts.dtype == np.float32


def test_projection_reproduces_real_2d_boxes(kitti_real):
    obj = read_labels(kitti_real / "label_2" / "000003.txt")
    obj = obj.subset(obj.type == "Car")
    calib = read_calib(kitti_real / "calib" / "000003.txt")
    bbox, trunc = image_boxes(obj.dimensions, obj.location, obj.rotation_y, calib.P2)
    np.testing.assert_allclose(bbox, obj.bbox, atol=2.5)  # labels are hand-drawn boxes
    np.testing.assert_allclose(
        observation_angle(obj.location, obj.rotation_y), obj.alpha, atol=0.01
    )
    assert trunc[0] == 0.0


def test_camera_lidar_round_trip(kitti_real):
    obj = read_labels(kitti_real / "label_2" / "000001.txt")
    obj = obj.subset(obj.type != "DontCare")
    calib = read_calib(kitti_real / "calib" / "000001.txt")
    for c in (calib, None):
        boxes = objects_to_boxes(obj, c)
        dims, loc, ry = boxes_to_camera(boxes, c)
        np.testing.assert_allclose(dims, obj.dimensions, atol=1e-12)
        np.testing.assert_allclose(loc, obj.location, atol=1e-9)
        np.testing.assert_allclose(ry, obj.rotation_y, atol=1e-3)
    lidar = objects_to_boxes(obj, calib)
    # The labelled truck stands about 69.7 m ahead, in front of the sensor.
    assert np.hypot(*lidar.centers[0, :2]) == pytest.approx(69.7, abs=0.1)


def test_format_parse_round_trip():
    obj = parse_labels(GT_LINE + " 0.75\n", "x")
    again = parse_labels(format_labels(obj), "y")
    np.testing.assert_allclose(again.location, obj.location)
    assert again.score[0] == 0.75


@pytest.mark.parametrize(
    "text, message",
    [
        ("Car 0.00 0 1.55 614.24 181.78\n", "x.txt:1: expected 15 or 16 fields, got 6"),
        (GT_LINE.replace("13.22", "abc") + "\n", "x.txt:1: field z: not a number"),
        (GT_LINE + " 1.7\n", "x.txt:1: field score: must lie in"),
        (
            GT_LINE + "\n" + GT_LINE.replace(" 0 1.55", " 0.5 1.55") + "\n",
            "x.txt:2: field occluded",
        ),
        (GT_LINE.replace("1.57 1.73", "-1.57 1.73") + "\n", "height/width/length"),
        (GT_LINE + " nan\n", "field score: not finite"),
    ],
)
def test_malformed_lines_name_file_line_and_field(text, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        parse_labels(text, "x.txt")


def test_calib_and_velodyne_errors(tmp_path):
    bad = tmp_path / "c.txt"
    bad.write_text("P2: 1 2 3\n")
    with pytest.raises(InputError, match="c.txt:1: field P2: expected 12"):
        read_calib(bad)
    bad.write_text("P2: " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(InputError, match="missing field R0_rect"):
        read_calib(bad)
    scan = tmp_path / "s.bin"
    scan.write_bytes(b"\0" * 20)
    with pytest.raises(InputError, match="multiple of 16"):
        read_velodyne(scan)
    pts = np.arange(8, dtype=np.float32).reshape(2, 4)
    write_velodyne(scan, pts)
    np.testing.assert_array_equal(read_velodyne(scan), pts)
