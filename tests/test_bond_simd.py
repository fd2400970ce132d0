"""The bond kernel's vector code paths against analytic solutions: many bonds at once, each loaded differently.

tests/test_bond.py checks one bond, which always runs the kernel's scalar tail. Here N_PAIRS = 20 independent pairs
(16 through 8-wide AVX-512 vectors plus a tail of 4, or 5 AVX2 vectors, or all scalar) lie on the x axis 5 mm apart.
Each pair k has its own rate (1 + k/N_PAIRS), so every bond carries a different load and breaks at a different step.
A transpose that swapped lanes, or rows of the scratch, would give a bond its neighbour's force. The same deck runs
on three builds of calib-lmp: the native one, one without AVX-512 and one without AVX. Each engine reports the
width it used (`CALIB_KERNEL simd W`).
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.errors import EngineError
from calib.model import engine
from calib.model.physics import BondGeometry
from calib.model.simulate import build_job
from calib.run import run_jobs
from calib.stages.run import load_with_overrides

pytestmark = pytest.mark.engine

D = 1.8e-3
R = D / 2
S0 = 1e-6           # surface gap inside a pair
PITCH = 5e-3        # pair k starts at x = k PITCH: neighbouring pairs are 1.4 mm apart, never bonded
N_PAIRS = 20
RMUL = 0.5
DT = 1e-6
STEPS = 1000
GEOM = BondGeometry.of(R, R, RMUL)
COLS = ["id", "x", "y", "z", "fx", "fy", "fz", "tqx", "tqy", "tqz"]
REL = 1e-4          # the constants are single precision (6e-8); the scalar single-bond tests agree to 1e-4

VARIANTS = {"native": (), "no-avx512": ("-mno-avx512f",), "scalar": ("-mno-avx", "-mno-avx2", "-mno-fma", "-mno-avx512f")}


@pytest.fixture(scope="module", params=list(VARIANTS))
def variant(request) -> tuple[str, str]:
    try:
        exe = engine.build(extra_flags=VARIANTS[request.param])
    except EngineError as exc:  # pragma: no cover - no LIGGGHTS on this machine
        pytest.skip(f"calib-lmp unavailable: {exc}")
    return request.param, str(exe)


def rate(k: int) -> float:
    return 1.0 + k / N_PAIRS


def deck(motion: str, kn: float, ten: float, coh: float) -> str:
    """N_PAIRS pairs; particle 2k+1 fixed, particle 2k+2 driven by its own fix (motion: stretch/shear/twist/bend)."""
    lines = ["atom_style granular", "atom_modify map array", "boundary f f f", "newton off",
             "communicate single vel yes", "units si",
             f"region box block -0.01 {N_PAIRS * PITCH + 0.01!r} -0.01 0.01 -0.01 0.01 units box",
             "create_box 1 box"]
    for k in range(N_PAIRS):
        lines.append(f"create_atoms 1 single {k * PITCH!r} 0 0 units box")
        lines.append(f"create_atoms 1 single {k * PITCH + D + S0!r} 0 0 units box")
    lines += [f"set atom * diameter {D!r} density 243", "neighbor 0.0005 bin", "neigh_modify delay 0",
              "pair_style gran model hooke/stiffness tangential history", "pair_coeff * *",
              "fix m1 all property/global kn peratomtypepair 1 5e3",
              "fix m2 all property/global kt peratomtypepair 1 5e3",
              "fix m3 all property/global gamman peratomtypepair 1 0",
              "fix m4 all property/global gammat peratomtypepair 1 0",
              "fix m5 all property/global coefficientFriction peratomtypepair 1 0.35",
              f"timestep {DT!r}",
              "group fixed id " + " ".join(str(2 * k + 1) for k in range(N_PAIRS)),
              "fix hold fixed move linear 0 0 0"]
    for k in range(N_PAIRS):
        x2, f = k * PITCH + D + S0, rate(k)
        lines.append(f"group p{k} id {2 * k + 2}")
        if motion == "stretch":
            lines.append(f"fix mv{k} p{k} move linear {0.02 * f!r} 0 0")
        elif motion == "shear":
            lines.append(f"fix mv{k} p{k} move linear 0 {0.02 * f!r} 0")
        elif motion == "twist":        # about the bond axis (the x axis through both centres)
            lines.append(f"fix mv{k} p{k} move rotate {x2!r} 0 0 1 0 0 {2.0 / f!r}")
        elif motion == "bend":         # about z through the contact point: pure bending
            lines.append(f"fix mv{k} p{k} move rotate {k * PITCH + R + S0 / 2!r} 0 0 0 0 1 {2.0 / f!r}")
        else:
            raise ValueError(motion)
    fmt = "%d" + " %.17g" * (len(COLS) - 1)
    lines += ["dump d all custom 10 atoms.dump id x y z fx fy fz tqx tqy tqz", f'dump_modify d format "{fmt}"',
              "fix pb all external pf/callback 1 1",
              f"calib_bond create pb gap 1e-05 rmul {RMUL!r} kn {kn!r} ks {kn!r} ten {ten!r} coh {coh!r}",
              "calib_bond breaks breaks.csv", f"run {STEPS}"]
    return "\n".join(lines) + "\n"


def run(exe: str, tmp: Path, text: str) -> tuple[dict[int, dict[int, np.ndarray]], pd.DataFrame, str]:
    (tmp / "deck.in").write_text(text)
    res = subprocess.run([exe, "-in", "deck.in"], cwd=tmp, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "ERROR" not in res.stdout, res.stdout[-2000:]
    frames: dict[int, dict[int, np.ndarray]] = {}
    lines = (tmp / "atoms.dump").read_text().splitlines()
    k = 0
    while k < len(lines):
        step, n = int(lines[k + 1]), int(lines[k + 3])
        rows = np.array([[float(v) for v in ln.split()] for ln in lines[k + 9:k + 9 + n]])
        frames[step] = {int(r[0]): r for r in rows}
        k += 9 + n
    return frames, pd.read_csv(tmp / "breaks.csv"), res.stdout


def breaks_by_pair(br: pd.DataFrame) -> dict[int, pd.Series]:
    out = {}
    for _, b in br.iterrows():
        ids = sorted((int(b["id1"]), int(b["id2"])))
        k = (ids[0] - 1) // 2
        assert ids == [2 * k + 1, 2 * k + 2], ids       # only the pairs' own bonds exist
        out[k] = b
    return out


# (motion, kn = ks, ten, coh, the measured load on the moving particle, its analytic value per unit of the
#  prescribed displacement or angle, the breaking load, mode)
CASES = {
    "stretch": (1e10, 1e5, 1e12, lambda r: -r[4], 1e10 * GEOM.area, 1e5 * GEOM.area, "tension"),
    "shear": (1e10, 1e12, 1e5, lambda r: -r[5], 1e10 * GEOM.area, 1e5 * GEOM.area, "shear"),
    "twist": (1e12, 1e9, 1e6, lambda r: -r[7], 1e12 * GEOM.polar, 1e6 * GEOM.polar / GEOM.rb, "shear"),
    "bend": (1e12, 1e6, 1e9, None, 1e12 * GEOM.inertia, 1e6 * GEOM.inertia / GEOM.rb, "tension"),
}


@pytest.mark.parametrize("motion", list(CASES))
def test_every_lane_matches_its_own_analytic_load(variant, motion, tmp_path):
    name, exe = variant
    kn, ten, coh, measure, stiffness, limit, mode = CASES[motion]
    frames, br, log = run(exe, tmp_path, deck(motion, kn, ten, coh))
    width = int(re.search(r"^CALIB_KERNEL simd (\d+)", log, re.M).group(1))
    assert width == 1 if name == "scalar" else width in ((1, 4) if name == "no-avx512" else (1, 4, 8)), width
    by_pair = breaks_by_pair(br)
    assert sorted(by_pair) == list(range(N_PAIRS)), f"{len(by_pair)} of {N_PAIRS} bonds broke"
    checked = 0
    for k in range(N_PAIRS):
        f = rate(k)
        b = by_pair[k]
        assert b["mode"] == mode, (k, b["mode"])
        # prescribed displacement (0.02 f m/s) or angle (pi f rad/s) per step
        per_step = (0.02 * f if motion in ("stretch", "shear") else math.pi * f) * DT
        # bending about the contact point also compresses the bond to second order (R theta^2 / 2, 2e-9 m: 0.2 %
        # of the strength here), which delays that break by about 2 steps
        slack = 1.5 + (0.005 * limit / (stiffness * per_step) if motion == "bend" else 0.0)
        assert int(b["step"]) == pytest.approx(limit / (stiffness * per_step), abs=slack), k
        for s, fr in frames.items():
            if s < 10 or s >= int(b["step"]):
                if s >= int(b["step"]):
                    assert np.all(fr[2 * k + 2][4:] == 0), (k, s)   # no force or torque after the break
                continue
            if motion == "bend":       # the torque on the fixed particle is the bending moment itself
                load = fr[2 * k + 1][9]
            else:
                load = measure(fr[2 * k + 2])
            assert load == pytest.approx(stiffness * per_step * s, rel=REL), (k, s)
            checked += 1
    assert checked > 5 * N_PAIRS


@pytest.mark.parametrize("motion", ["stretch", "bend"])
def test_every_build_gives_the_scalar_builds_bits(motion, tmp_path):
    """The 8-, 4- and 1-wide paths do the same IEEE operations (no rsqrt estimate, no contracted FMA), so the
    native and no-AVX-512 builds write the scalar build's dump and breaks byte for byte."""
    kn, ten, coh = CASES[motion][:3]
    out = {}
    for name, flags in VARIANTS.items():
        (tmp_path / name).mkdir()
        run(str(engine.build(extra_flags=flags)), tmp_path / name, deck(motion, kn, ten, coh))
        out[name] = [(tmp_path / name / f).read_bytes() for f in ("atoms.dump", "breaks.csv")]
    assert all(out[name] == out["scalar"] for name in VARIANTS), [n for n in VARIANTS if out[n] != out["scalar"]]


def test_a_tiny_cut_is_the_same_on_the_native_and_the_scalar_build(tmp_path, monkeypatch):
    """The whole tiny cut (campaigns/tiny.toml: bonds, implicit shear dashpots, contacts, the blade) on the native
    build and on the scalar one: the force series and every break byte for byte, so a run does not depend on the
    CPU it ran on."""
    job = build_job(load_with_overrides(Path(__file__).resolve().parents[1] / "campaigns" / "tiny.toml", None))
    got = {}
    for name in ("native", "scalar"):
        monkeypatch.setenv("CALIB_ENGINE", str(engine.build(extra_flags=VARIANTS[name])))
        rep = run_jobs([job], tmp_path / name, n_jobs=1, quiet=True)
        run_dir = Path(rep.rows["run_dir"].iloc[0])
        got[name] = [(run_dir / f).read_bytes() for f in ("series.csv", "breaks_raw.csv")]
    assert got["native"] == got["scalar"]
