"""calib's architecture: every import between its top-level modules and packages points down the layers below.

A unit is a top-level module or package of calib/ (calib/loop/driver.py is in the unit "loop"). A unit may import
only units of lower layers; units of one layer do not import each other. Imports are read from the source (ast),
including function-local ones; every unit must be placed in a layer, so a new module has to be given one.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

CALIB = Path(__file__).resolve().parents[1] / "calib"

LAYERS = [
    {"errors"},
    {"__init__", "io"},                                                        # plain helpers, no model
    {"plots", "effects", "data"},
    {"design"},                                                                # pure designs, their ANOVA
    {"model", "stats"},                                                        # one run: spec, packing, Job, engine
    {"run"},                                                                   # the runner, the row runner
    {"stages", "calibrate", "loop"},                                           # the workflows
    {"cli"},
]
LAYER = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def unit_of(path: Path) -> str:
    rel = path.relative_to(CALIB)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


UNITS = {unit_of(f) for f in CALIB.rglob("*.py")}


def imported_units(path: Path) -> set[str]:
    """Units of calib a source file imports (absolute or relative)."""
    rel = path.relative_to(CALIB.parent).with_suffix("")
    package = list(rel.parts if rel.name == "__init__" else rel.parts[:-1])
    if rel.name == "__init__":
        package = package[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name.split(".") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            mod = base + (node.module.split(".") if node.module else [])
            names = [mod + [a.name] if mod == ["calib"] else mod for a in node.names]
        else:
            continue
        found |= {n[1] if n[1] in UNITS else "__init__" for n in names if len(n) > 1 and n[0] == "calib"}
    return found  # a name of calib/__init__.py itself (__version__) is the unit "__init__"


def edges() -> list[tuple[str, str, str]]:
    return sorted({(unit_of(f), u, str(f.relative_to(CALIB.parent))) for f in CALIB.rglob("*.py")
                   for u in imported_units(f) if u != unit_of(f)})


def test_every_unit_has_a_layer():
    assert UNITS - set(LAYER) == set()


def test_every_import_points_down():
    up = [f"{where}: {a} (layer {LAYER[a]}) imports {b} (layer {LAYER[b]})" for a, b, where in edges()
          if LAYER[b] >= LAYER[a]]
    assert up == []


@pytest.mark.parametrize("source, expected", [
    ("from ..model import spec\nfrom ..run import run_jobs\n", {"model", "run"}),
    ("from ..errors import SpecError\nimport calib.model.pack\n", {"errors", "model"}),
    ("def f():\n    from calib.loop.driver import drive\n", {"loop"}),
    ("from calib import model, plots\nfrom .. import stats\n", {"model", "plots", "stats"}),
    ("from . import workflow\nimport calib\n", set()),
])
def test_imports_are_read_relative_and_absolute(tmp_path, source, expected, monkeypatch):
    """The reader itself, on a file placed at calib/stages/x.py (relative imports resolve from calib.stages)."""
    fake = tmp_path / "calib" / "stages" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text(source)
    monkeypatch.setattr(f"{__name__}.CALIB", tmp_path / "calib")
    assert imported_units(fake) - {"stages"} == expected
