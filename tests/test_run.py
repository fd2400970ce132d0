"""`calib run` end to end on the real engine, on the tiny straw (campaigns/tiny.toml, about 500 spheres)."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.model import pack, spec

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"
pytestmark = pytest.mark.engine


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    res = CliRunner().invoke(app, ["run", str(TINY), "--out", str(out), "--vtk", "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_products_and_summary(tiny_run):
    for name in ("cut.in", "log.txt", "force.csv", "breaks.csv", "force.png", "summary.json",
                 "vtk/particles.vtu", "vtk/bonds.vtu", "vtk/blade.vtu"):
        assert (tiny_run / name).exists(), name
    s = json.loads((tiny_run / "summary.json").read_text())
    for key in ("f_max_N", "displacement_at_f_max_mm", "cut_complete", "bonds_total", "bonds_broken", "particles",
                "solid_fraction", "dt_s", "steps", "wall_s", "engine", "params"):
        assert key in s, key
    assert s["params"]["pb_kn"] == 2e9 and s["params"]["ball_facet_kn"] == 17662.0  # every parameter echoed
    assert s["solid_fraction"] >= 0.55
    assert s["cut_complete"] is True and s["stop_reason"] == "severed"
    f = pd.read_csv(tiny_run / "force.csv")
    assert list(f.columns) == ["time_s", "displacement_mm", "force_N", "bonds_intact"]
    assert s["f_max_N"] == pytest.approx(f["force_N"].max())


def test_force_rises_peaks_and_drops(tiny_run):
    f = pd.read_csv(tiny_run / "force.csv")
    before = f[f["displacement_mm"] < 0]["force_N"]
    assert before.abs().max() < 1e-9  # no force before the blade reaches the straw
    i = int(f["force_N"].values.argmax())
    assert 0 < i < len(f) - 1
    assert f["force_N"].iloc[-1] < 0.2 * f["force_N"].max()  # fallen at the end (severed)
    assert f["bonds_intact"].iloc[-1] < f["bonds_intact"].iloc[0]


def test_breaks_lie_near_the_blade_plane(tiny_run):
    b = pd.read_csv(tiny_run / "breaks.csv")
    s = json.loads((tiny_run / "summary.json").read_text())
    assert len(b) == s["bonds_broken"] > 0
    dp = s["params"]["particle_diameter_mm"] * 1e-3
    # the blade is 3 mm thick: breaks within its half-thickness plus a few particle diameters of x = 0
    assert np.median(np.abs(b["x"])) < 1.5e-3 + 2 * dp
    assert (np.abs(b["x"]) < 1.5e-3 + 4 * dp).mean() > 0.9
    assert set(b["mode"]) <= {"tension", "shear", "lost"}


def test_same_seed_identical_other_seed_differs(tmp_path, monkeypatch):
    s1 = spec.load(TINY)
    p1 = pack.make_packing(s1.params)
    p1b = pack.make_packing(s1.params)
    p2 = pack.make_packing(s1.with_values({"seed": 2}).params)
    assert np.array_equal(p1.x, p1b.x)
    assert len(p1.x) != len(p2.x) or not np.allclose(p1.x, p2.x)
    assert p2.info["solid_fraction"] >= 0.55
    # the engine itself is deterministic: two fresh stores give identical summaries
    outs = []
    for k in range(2):
        monkeypatch.setenv("CALIB_STORE", str(tmp_path / f"store{k}"))
        res = CliRunner().invoke(app, ["run", str(TINY), "--out", str(tmp_path / f"o{k}"), "--quiet"])
        assert res.exit_code == 0, res.output
        s = json.loads((tmp_path / f"o{k}" / "summary.json").read_text())
        outs.append({k: v for k, v in s.items() if k not in ("wall_s", "run_dir", "status", "bond_model_s")})
    assert outs[0] == outs[1]
