"""The packages' layering, read from every import statement (function-level ones too):
the library never reaches into the simulation, the simulation never into the suite,
and nothing shipped imports the benchmarks (which are not part of the distribution)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "adathresh": {"sim", "weather", "scenarios", "benchmarks"},
    "sim": {"scenarios", "benchmarks"},
    "weather": {"scenarios", "benchmarks"},
    "scenarios": {"benchmarks"},
}


def imported_packages(path: Path) -> set[str]:
    """The top-level packages a module's import statements name."""
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_import_reaches_up_a_layer(package):
    wrong = {
        str(path.relative_to(ROOT)): sorted(imported_packages(path) & FORBIDDEN[package])
        for path in sorted((ROOT / package).rglob("*.py"))
    }
    assert {k: v for k, v in wrong.items() if v} == {}


def test_the_check_sees_imports_inside_functions(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\n\ndef f():\n    from benchmarks.timings import main\n")
    assert imported_packages(module) == {"os", "benchmarks"}
