"""Docs that cannot go stale: committed figures and README tables against what the code makes."""

import json
import math

import pytest

from scenarios.docs import BLOCKS, FIGURES, README, readme_blocks, render_readme
from scenarios.weather_figures import figure_numbers


def _same(recorded, computed, where="numbers"):
    """Equal structure, equal integers and strings, floats to 1e-9 relative."""
    if isinstance(computed, dict):
        assert isinstance(recorded, dict) and set(recorded) == set(computed), where
        for key in computed:
            _same(recorded[key], computed[key], f"{where}.{key}")
    elif isinstance(computed, list | tuple):
        assert isinstance(recorded, list) and len(recorded) == len(computed), where
        for i, (r, c) in enumerate(zip(recorded, computed, strict=True)):
            _same(r, c, f"{where}[{i}]")
    elif isinstance(computed, float):
        assert math.isclose(recorded, computed, rel_tol=1e-9, abs_tol=1e-12), (
            where,
            recorded,
            computed,
        )
    else:
        assert recorded == computed, (where, recorded, computed)


@pytest.fixture(scope="module")
def numbers():
    return figure_numbers()


def test_every_figure_has_the_numbers_it_was_drawn_from():
    images = {p.stem for p in FIGURES.glob("*.png")}
    tables = {p.stem for p in FIGURES.glob("*.json")}
    assert images and images == tables


def test_committed_figures_show_what_the_code_computes_today(numbers):
    assert set(numbers) == {p.stem for p in FIGURES.glob("*.json")}
    for stem, computed in numbers.items():
        recorded = json.loads((FIGURES / f"{stem}.json").read_text())
        # a figure that drifted from the code: run `make docs` (and say why in the commit)
        _same(recorded, json.loads(json.dumps(computed)), stem)


def test_a_drifted_count_is_caught(numbers):
    # the check itself: one return moved between sources must fail it
    recorded = json.loads(json.dumps(numbers["weather_rain"]))
    recorded["returns_after"]["GROUND"] -= 3
    with pytest.raises(AssertionError, match="GROUND"):
        _same(recorded, numbers["weather_rain"], "weather_rain")


def test_readme_tables_are_what_the_code_prints():
    text = README.read_text()
    blocks = readme_blocks(text)
    assert set(blocks) == set(BLOCKS)  # every generator has its place, every block a source
    assert render_readme(text) == text, "README out of date: run `make docs`"


def test_threshold_table_is_the_paper_preset():
    table = BLOCKS["threshold-table"]().splitlines()
    values = [c.strip() for c in table[2].strip("|").split("|")]
    # the paper's curve at 0..60 m (DESIGN.md section 1) and the plateau k
    assert values == [
        "thr(d)",
        "0.683",
        "0.620",
        "0.553",
        "0.482",
        "0.407",
        "0.328",
        "0.245",
        "0.6",
    ]


def _wobbled(doc):
    """``doc`` with every non-zero float moved by one unit in the last place (what another
    summation order does to it)."""
    import numpy as np

    if isinstance(doc, float):
        return float(np.nextafter(doc, np.inf)) if doc else doc
    if isinstance(doc, dict):
        return {k: _wobbled(v) for k, v in doc.items()}
    if isinstance(doc, list | tuple):
        return [_wobbled(v) for v in doc]
    return doc


def test_records_are_byte_stable_when_the_last_bits_change(numbers, tmp_path):
    from scenarios.docs import FIDELITY
    from scenarios.formatting import significant
    from scenarios.weather_figures import write_numbers

    # the churn `make docs` made in docs/fidelity.json on an unchanged tree
    assert significant(0.3104964932908648) == significant(0.3104964932908649) == 0.310496493291
    assert significant({"a": (0.4279670403722839, 3, "x")}) == {"a": [0.427967040372, 3, "x"]}
    for stem in ("weather_fog_crossover", "weather_rain"):
        a = write_numbers(tmp_path / "a" / f"{stem}.png", numbers[stem]).read_bytes()
        b = write_numbers(tmp_path / "b" / f"{stem}.png", _wobbled(numbers[stem])).read_bytes()
        assert a == b
    # what make docs committed is already rounded (rewriting it changes nothing)
    for path in [FIDELITY, *FIGURES.glob("*.json")]:
        if path.is_file():
            record = json.loads(path.read_text())
            assert significant(record) == record, path
