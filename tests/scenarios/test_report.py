"""The HTML report and the details it reads: consistency with the records, re-simulated
frames, per-bin rates, the page as a browser shows it."""

import base64
import io
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from scenarios.catalog import load_catalog
from scenarios.closed_loop import simulate
from scenarios.records import read_records, run_key
from scenarios.report import (
    markdown_to_html,
    rates_by_bin,
    resimulate,
    table,
    worst_events,
)
from scenarios.scoring import EpisodeDetails
from tests.scenarios.helpers import one_line_error, run

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip


@pytest.fixture(scope="module")
def stopped_car():
    """A stopped car 60 m ahead under single 0.99 (it is hit: the filter keeps nothing)."""
    spec = load_catalog([]).get("stopped-car-car").spec("single:0.99", 0, smoke=True)
    return spec, *simulate(spec, details=True)


def test_details_agree_with_the_record(stopped_car):
    _, record, details = stopped_car
    det, obj = details.detections, details.objects
    assert details.key == (
        record.scenario, record.weather, record.rig, record.filter, "production", 0
    )  # fmt: skip
    assert obj["found"].mean() == pytest.approx(record.recall)
    in_range = det["kept"] & (det["distance_m"] <= 60.0)
    if in_range.any():
        assert det["true_positive"].sum() / in_range.sum() == pytest.approx(record.precision)
    else:
        assert record.precision is None  # nothing kept: no precision to speak of
    false = in_range.sum() - det["true_positive"].sum()
    assert false / record.frames == pytest.approx(record.fp_per_frame)
    assert (det["true_positive"] <= (det["kept"] & det["real"])).all()  # a TP is kept and real
    np.testing.assert_array_equal(det["kept"], det["score"] >= 0.99)  # single 0.99
    kinds = [e["kind"] for e in details.events]
    assert kinds.count("collision") == record.collisions == 1
    assert kinds.count("missed") == record.missed_brakes
    assert kinds.count("phantom") == record.phantom_brakes
    collision = next(e for e in details.events if e["kind"] == "collision")
    assert collision["frame"] == record.frames - 1  # the loop stops at the first touch


def test_details_survive_their_file(stopped_car, tmp_path):
    _, _, details = stopped_car
    path = details.save(tmp_path / EpisodeDetails.file_name(details.key))
    back = EpisodeDetails.load(path)
    assert back.key == details.key and back.events == details.events
    for name, column in details.detections.items():
        np.testing.assert_array_equal(back.detections[name], column)


def test_a_resimulated_frame_is_the_frame_the_run_saw(stopped_car):
    spec, _, details = stopped_car
    det = details.detections
    for index in (0, int(det["frame"].max())):
        _, frame = resimulate(spec, index)
        rows = det["frame"] == index
        np.testing.assert_array_equal(frame.detections.boxes.scores, det["score"][rows])
        np.testing.assert_array_equal(frame.kept, det["kept"][rows])


def _details(filter_, object_d, found, det_d, kept, tp):
    n, k = len(det_d), len(object_d)
    return EpisodeDetails(
        ("s", "clear", "car_1x32", filter_, 0),
        {"frame": np.zeros(n, np.int32), "score": np.full(n, 0.6), "distance_m": np.array(det_d),
         "kept": np.array(kept), "real": np.array(tp), "true_positive": np.array(tp),
         "source": np.zeros(n, np.uint8)},
        {"frame": np.zeros(k, np.int32), "distance_m": np.array(object_d),
         "found": np.array(found)},
    )  # fmt: skip


def test_rates_per_bin_count_by_distance():
    a = _details(
        "paper",
        [5, 15, 15, 55],
        [True, True, False, False],
        [5, 15, 25, 25],
        [True, True, True, False],
        [True, True, False, False],
    )
    b = _details("paper", [15], [True], [15], [True], [True])  # pooled with a
    rates = rates_by_bin([a, b])["paper"]
    recall = [(p.k, p.n) for p in rates["recall"]]
    precision = [(p.k, p.n) for p in rates["precision"]]
    assert recall == [(1, 1), (2, 3), (0, 0), (0, 0), (0, 0), (0, 1)]
    assert precision == [(1, 1), (2, 2), (0, 1), (0, 0), (0, 0), (0, 0)]
    assert rates["recall"][2].p is None  # no vehicle there: undefined, not zero


def test_worst_events_take_the_kinds_in_turn():
    def d(*events):
        return EpisodeDetails(("s", "w", "r", "f", 0), {}, {}, tuple(events))

    phantom = [{"kind": "phantom", "time_s": t, "frame": 0, "peak_decel_mps2": p}
               for t, p in ((1.0, 3.0), (2.0, 7.0))]  # fmt: skip
    missed = {"kind": "missed", "time_s": 4.0, "frame": 0}
    hit = {"kind": "collision", "time_s": 5.0, "frame": 0}
    picked = [e for _, e in worst_events([d(*phantom), d(missed, hit)], 3)]
    assert picked == [hit, missed, phantom[1]]
    assert len(worst_events([d(*phantom)], 9)) == 2


def test_markdown_tables_become_html_tables():
    text = table(["a", "b & c"], [["x", 1], ["y<", None]]) + "\nnote: 2 rows"
    page = markdown_to_html(text)
    assert page.count("<tr>") == 3 and "<th>b &amp; c</th>" in page and "<td>y&lt;</td>" in page
    assert "<p>note: 2 rows</p>" in page


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from scenarios.cli import main

    out = tmp_path_factory.mktemp("report") / "run"
    code = main(["run", "--scenario", "stopped-car-car", "--filter", "single:0.5", "--filter",
                 "paper", "--duration-s", "5", "--details", "-q", "-o", str(out)])  # fmt: skip
    assert code == 0
    return out


def _chromium(*argv):
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    if binary is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium)")
    return [binary, *CHROMIUM_FLAGS, *argv]


def test_the_report_opens_in_a_browser_with_every_figure(run_dir, tmp_path, capsys):
    page = tmp_path / "report.html"
    code, out, err = run(capsys, "report", run_dir, "-o", page, "--events", "2", "-q")
    assert code == 0, err
    text = page.read_text()
    images = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 3 + 2  # fronts, Figure 3, per-bin rates, two events
    from PIL import Image

    for data in images:  # every figure decodes whole (a truncated PNG would raise)
        with Image.open(io.BytesIO(base64.b64decode(data))) as figure:
            figure.load()
            assert min(figure.size) > 200
    assert "http" not in text.replace("http://www.w3.org", "")  # self-contained
    for section in ("Summary", "Pareto front", "Score vs distance", "per distance bin",
                    "worst events", "collision at"):  # fmt: skip
        assert section in text, section
    records = read_records(run_dir / "records.jsonl")
    assert {r.filter for r in records} == {"single:0.5", "paper", "oracle"}
    assert len(list((run_dir / "details").glob("*.npz"))) == len(records)

    profile = tmp_path / "profile"
    dom = subprocess.run(
        _chromium(f"--user-data-dir={profile}", "--dump-dom", page.as_uri()),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert "figures loaded: 5 of 5" in dom.stdout, dom.stdout[-500:]
    broken = tmp_path / "broken.html"  # the check itself: one figure that cannot decode
    broken.write_text(text.replace(images[1], "AAAA" + images[1][:100], 1))
    dom = subprocess.run(
        _chromium(f"--user-data-dir={profile}", "--dump-dom", broken.as_uri()),
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert "figures loaded: 4 of 5" in dom.stdout, dom.stdout[-500:]
    shot = tmp_path / "page.png"
    subprocess.run(
        _chromium(f"--user-data-dir={profile}2", "--window-size=1200,2400",
                  f"--screenshot={shot}", page.as_uri()),
        capture_output=True, timeout=120, check=True,
    )  # fmt: skip
    pixels = np.asarray(Image.open(shot).convert("L"), float)
    assert pixels.shape == (2400, 1200) and pixels.std() > 10  # not a blank page


def test_without_details_the_report_says_how_to_get_them(run_dir, tmp_path, capsys):
    bare = tmp_path / "bare"
    shutil.copytree(run_dir, bare, ignore=shutil.ignore_patterns("details"))
    code, _, err = run(capsys, "report", bare, "-o", tmp_path / "r.html", "-q")
    assert code == 0, err
    text = (tmp_path / "r.html").read_text()
    assert text.count("<img ") == 1 and "run with --details" in text


def test_report_bad_input_is_one_line(run_dir, tmp_path, capsys, monkeypatch):
    one_line_error(capsys, "report", tmp_path, "-o", tmp_path / "r.html", match="no such manifest")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    one_line_error(capsys, "report", run_dir, "-o", tmp_path / "r.html",
                   match="pip install 'adathresh[viz]'")  # fmt: skip
    assert not (tmp_path / "r.html").exists()


def test_run_keys_name_details_files_uniquely(stopped_car):
    spec, record, _ = stopped_car
    assert run_key(spec) == run_key(record)
    names = {EpisodeDetails.file_name((*run_key(spec)[:4], seed)) for seed in range(100)}
    assert len(names) == 100
