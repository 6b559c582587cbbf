import json

import numpy as np
import pytest

from adathresh.params import load_model, model_from_dict, resolve_params, save_model
from adathresh.thresholds import (
    PAPER,
    BinnedThreshold,
    ConstantThreshold,
    InterpolatedThreshold,
    PerClassThreshold,
    QuadraticThreshold,
)
from adathresh.types import InputError

MODELS = [
    ConstantThreshold(0.5),
    PAPER,
    QuadraticThreshold(-1e-5, -0.005, 0.7, delta_m=45.0, k=None),
    BinnedThreshold(np.array([0.0, 10, 30, 60]), np.array([0.7, 0.5, 0.3])),
    InterpolatedThreshold(np.array([0.0, 30, 60]), np.array([0.7, 0.5, 0.3])),
    PerClassThreshold({"Car": PAPER, "Pedestrian": ConstantThreshold(0.3)}, ConstantThreshold(0.5)),
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_round_trip_preserves_thresholds(tmp_path, model):
    path = save_model(tmp_path / "p.json", model, {"note": "test"})
    loaded = load_model(path)
    d = np.linspace(0, 100, 201)
    labels = np.array(["Car", "Pedestrian", "Cyclist"] * 67)[:201]
    np.testing.assert_array_equal(loaded(d, labels), model(d, labels))
    assert json.loads(path.read_text())["schema_version"] == 1


@pytest.mark.parametrize(
    "doc, field",
    [
        ({"type": "constant", "value": 0.5, "valu": 1}, "unknown key"),
        ({"type": "constnt", "value": 0.5}, "model.type"),
        ({"type": "constant"}, "missing key"),
        ({"type": "constant", "value": float("nan")}, "model.value"),
        ({"type": "binned", "edges_m": [0, 20, 10], "values": [0.5, 0.5]}, "model.edges_m"),
        ({"type": "binned", "edges_m": [0, 10, 20], "values": [0.5, 1.5]}, "model.values"),
        ({"type": "quadratic", "alpha": 0, "beta": 0, "gamma": 0.5, "k": 2}, "model.k"),
        (
            {
                "type": "per_class",
                "classes": {"Car": {"type": "constant", "value": -1}},
                "default": {"type": "constant", "value": 0.5},
            },
            "model.classes.Car.value",
        ),
    ],
)
def test_bad_documents_name_the_field(doc, field):
    with pytest.raises(InputError, match=field):
        model_from_dict(doc)


def test_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1, "model": {"type": "constant", "value": NaN}}')
    with pytest.raises(InputError, match="model.value"):
        load_model(bad)
    bad.write_text('{"schema_version": 2, "model": {"type": "constant", "value": 0.5}}')
    with pytest.raises(InputError, match="schema_version"):
        load_model(bad)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_model(bad)


def test_presets():
    assert resolve_params("paper") is PAPER
    assert resolve_params("single:0.42") == ConstantThreshold(0.42)
    for spec in ("single:abc", "single:1.7", "no-such-file.json"):
        with pytest.raises(InputError):
            resolve_params(spec)


def test_save_is_atomic_on_failure(tmp_path):
    class Unserialisable:
        pass

    path = tmp_path / "p.json"
    with pytest.raises(TypeError):
        save_model(path, Unserialisable())
    assert list(tmp_path.iterdir()) == []
