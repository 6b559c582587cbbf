"""The detector's acceptance tables: end to end on a tiny run, and their formatting."""

import pytest

from scenarios.detector_tables import FILTERS, format_kitti_real, format_table1, real_kitti, table1
from tests.conftest import KITTI_REAL


def test_table1_counts_as_the_devkit_and_every_labelled_car(tmp_path):
    rows = table1(tmp_path, "car_1x32", seeds=(100,), frames=3)
    assert [r["filter"] for r in rows] == list(FILTERS)
    for r in rows:
        # the devkit's recall counts moderate cars only: never fewer found than it misses
        # among all labelled ones (a far car with 3 returns counts there)
        assert r["tp"] + r["fn"] <= r["n_gt"]
        if r["recall"] is not None and r["recall_all_labelled"] is not None:
            assert r["recall"] >= r["recall_all_labelled"]
    # single thresholds keep fewer boxes as they rise
    kept = [r["tp"] + r["fp"] for r in rows[:3]]
    assert kept == sorted(kept, reverse=True)
    record = {"table1": {"car_1x32": rows}}
    text = format_table1(record)
    assert "| single 0.5 |" in text and "0.807 / 0.847" in text  # the paper's column


@pytest.mark.skipif(not (KITTI_REAL / "velodyne").is_dir(), reason="no real KITTI frames")
def test_real_kitti_frames_are_reported_car_by_car():
    real = real_kitti(KITTI_REAL)
    assert set(real["rates"]) == {"single 0.3", "single 0.5"}
    assert len(real["cars"]) == 5  # the six frames' labelled cars
    assert all(0.0 <= c[k] <= 1.0 for c in real["cars"] for k in ("iou_3d", "bev_iou"))
    assert format_kitti_real({"kitti_real": real}).count("\n| 0000") == 5


def test_distance_pattern_counts_every_car_and_every_box_per_bin(tmp_path):
    from adathresh.kitti.dataset import load_labelled_set
    from scenarios.detector_tables import PATTERN_EDGES_M, distance_pattern, format_pattern

    rows = distance_pattern(tmp_path, "car_1x32", seeds=(100,), frames=3)
    assert [(r["from_m"], r["to_m"]) for r in rows] == list(
        zip(PATTERN_EDGES_M[:-1], PATTERN_EDGES_M[1:], strict=True)
    )
    # conservation: the bins hold every labelled car and every Car box within 70 m
    data = next(tmp_path.iterdir())
    labelled = load_labelled_set(data / "data" / "label_2", data / "det")
    cars = sum(int((o.type == "Car").sum()) for o in labelled.gt.values())
    assert sum(r["ground_truth"] for r in rows) == cars > 0
    for r in rows:  # a higher threshold keeps fewer boxes in every bin
        counts = list(r["detections"].values())
        assert counts == sorted(counts, reverse=True)
    text = format_pattern({"distance_pattern": {"car_1x32": rows}})
    assert text.count("\n| ") == len(rows) and "| 10-20 |" in text  # a line per bin


def test_clutter_counts_false_positives_by_source_per_rig(tmp_path):
    from scenarios.detector_tables import CLUTTER, clutter, format_clutter

    rows = clutter(tmp_path, 3, "car_1x32")
    assert [r["scenario"] for r in rows] == list(CLUTTER)
    bushes = rows[list(CLUTTER).index("dense roadside vegetation, empty road")]
    for label in ("single 0.5", "paper"):
        fp = bushes[label]
        # on an empty road every kept box is clutter, counted once by its main source
        assert fp["fp_per_frame"] * 3 == pytest.approx(sum(fp["by_source"].values()))
        assert set(fp["by_source"]) <= {"VEGETATION", "STRUCTURE", "GROUND", "NOISE"}
    assert bushes["single 0.5"]["fp_per_frame"] > 0
    text = format_clutter({"clutter": {"car_1x32": rows, "bus_6x32": rows}})
    assert text.count("| car (HDL-32E) |") == text.count("| bus (6 VLP-32C) |") == len(CLUTTER)
