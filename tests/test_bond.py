"""calib's parallel bond (engine/calib_lmp.cpp) against analytic solutions, on the real engine.

Two spheres (1.8 mm, 243 kg/m3) a small surface gap apart; particle 1 held by `fix move linear 0 0 0`, particle 2
driven by `fix move linear` (stretch, compression, shear) or `fix move rotate` (bending, twisting). Both particles
follow the prescribed motion exactly, so there is no dynamics: the timestep only sets the resolution.

The measurement is independent of the bond code's own output: forces and torques are those LIGGGHTS holds in its
per-atom arrays at output time (`dump custom ... fx fy fz tqx tqy tqz`), after fix external has added the bond force
in post_force (fix move does not touch f or torque; checked below). Expected values are hand formulas with
calib.model.physics.BondGeometry / breaking_loads. The bond dump (`calib_bond dump`) is only used where the test is
about the bond's own bookkeeping (bond counts).

Verified on this LIGGGHTS 3.8: `fix move rotate` sets omega (= 2 pi / period about the axis) as well as x and v,
and `fix move linear` leaves omega at zero, so the bond sees exactly the prescribed relative rotation.
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.decks import PREAMBLE, contacts
from calib.model.physics import BondGeometry, breaking_loads

pytestmark = pytest.mark.engine

D = 1.8e-3           # particle diameter (m)
R = D / 2
S0 = 1e-6            # initial surface gap (m): the linear contact does not act
GAP = 1e-5           # bond formation tolerance (m)
RMUL = 0.5
DT = 1e-6
KN_CONTACT = 5e3     # hooke/stiffness ball-ball kn (N/m)
GEOM = BondGeometry.of(R, R, RMUL)
COLS = ["id", "x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "fx", "fy", "fz", "tqx", "tqy", "tqz"]
REL = 0.02           # the brief's tolerance


# ----------------------------------------------------------------------------------------------- deck and run


def header(gap_surface: float = S0, kn_contact: float = KN_CONTACT) -> str:
    x2 = D + gap_surface
    return PREAMBLE + f"""\
region box block -0.01 0.01 -0.01 0.01 -0.01 0.01 units box
create_box 1 box
create_atoms 1 single 0 0 0 units box
create_atoms 1 single {x2!r} 0 0 units box
set atom * diameter {D!r} density 243
neighbor 0.0005 bin
neigh_modify delay 0
{contacts(repr(kn_contact))}
timestep {DT!r}
group p1 id 1
group p2 id 2
fix mv1 p1 move linear 0 0 0
"""


def dump_line(every: int = 1) -> str:
    fmt = "%d" + " %.17g" * (len(COLS) - 1)
    return (f"dump d all custom {every} atoms.dump id x y z vx vy vz omegax omegay omegaz fx fy fz tqx tqy tqz\n"
            f'dump_modify d format "{fmt}"\n')


def bond_lines(kn: float, ks: float, ten: float, coh: float, gap: float = GAP, dump_every: int = 0) -> str:
    text = (f"fix pb all external pf/callback 1 1\n"
            f"calib_bond create pb gap {gap!r} rmul {RMUL!r} kn {kn!r} ks {ks!r} ten {ten!r} coh {coh!r}\n"
            f"calib_bond breaks breaks.csv\n")
    if dump_every:
        text += f"calib_bond dump bonds.csv every {dump_every}\n"
    return text


def run_engine(exe: str, tmp: Path, deck: str, ok: bool = True) -> tuple[int, str]:
    (tmp / "deck.in").write_text(deck)
    with open(tmp / "log.txt", "w") as log:
        res = subprocess.run([exe, "-in", "deck.in"], cwd=tmp, stdout=log, stderr=subprocess.STDOUT, timeout=120)
    text = (tmp / "log.txt").read_text(errors="replace")
    errors = [ln for ln in text.splitlines() if ln.startswith("ERROR")]
    if ok:
        assert res.returncode == 0, f"engine exit {res.returncode}:\n{text[-2000:]}"
        assert not errors, errors
    return res.returncode, text


def read_dump(path: Path) -> dict[int, dict[int, dict[str, float]]]:
    """step -> atom id -> column -> value (a step written twice, e.g. at a run's setup, must agree)."""
    out: dict[int, dict[int, dict[str, float]]] = {}
    lines = path.read_text().splitlines()
    k = 0
    while k < len(lines):
        assert lines[k] == "ITEM: TIMESTEP", lines[k]
        step = int(lines[k + 1])
        n = int(lines[k + 3])
        assert lines[k + 8].startswith("ITEM: ATOMS")
        frame = {}
        for ln in lines[k + 9:k + 9 + n]:
            vals = [float(v) for v in ln.split()]
            row = dict(zip(COLS, vals))
            frame[int(row["id"])] = row
        if step in out:
            for i in frame:
                for c in COLS:
                    assert frame[i][c] == pytest.approx(out[step][i][c], rel=1e-12, abs=1e-300), (step, i, c)
        out[step] = frame
        k += 9 + n
    return out


def vec(row: dict[str, float], *cols: str) -> np.ndarray:
    return np.array([row[c] for c in cols])


def pos(row):
    return vec(row, "x", "y", "z")


def force(row):
    return vec(row, "fx", "fy", "fz")


def torque(row):
    return vec(row, "tqx", "tqy", "tqz")


def omega(row):
    return vec(row, "wx", "wy", "wz")


def read_breaks(tmp: Path) -> pd.DataFrame:
    return pd.read_csv(tmp / "breaks.csv")


def report(name: str, **vals: float) -> None:
    """Measured vs analytic, visible with pytest -s."""
    print(f"\n[{name}] " + ", ".join(f"{k}={v:.6g}" for k, v in vals.items()))


# ------------------------------------------------------------------------------------------------------ tests


def test_normal_stiffness_tension(exe, tmp_path):
    """Stretch by delta: force on particle 2 = -pb_kn A delta along the bond, particle 1 gets the opposite."""
    kn = 1e10
    v = 0.04
    deck = header() + f"fix mv2 p2 move linear {v!r} 0 0\n" + dump_line(100) + bond_lines(kn, kn, 1e12, 1e12) + \
        "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    x20 = pos(frames[0][2])
    assert sorted(frames) == list(range(0, 1001, 100))
    for step, fr in frames.items():
        delta = pos(fr[2])[0] - x20[0]
        assert delta == pytest.approx(v * step * DT, rel=1e-9, abs=1e-15)
        expected = -kn * GEOM.area * delta
        f2, f1 = force(fr[2]), force(fr[1])
        assert f2[0] == pytest.approx(expected, rel=REL, abs=1e-12)
        assert abs(f2[1]) < 1e-12 and abs(f2[2]) < 1e-12
        np.testing.assert_allclose(f1, -f2, rtol=1e-12, atol=1e-15)
        assert np.all(omega(fr[2]) == 0)
    fr = frames[1000]
    report("normal stiffness, tension", delta_m=pos(fr[2])[0] - x20[0], F_measured_N=-force(fr[2])[0],
           F_analytic_N=kn * GEOM.area * v * 1000 * DT)
    assert read_breaks(tmp_path).empty


def test_normal_stiffness_compression_adds_contact(exe, tmp_path):
    """Compression: bond spring pb_kn A |delta| plus, once the spheres overlap, the linear contact kn x overlap."""
    kn = 1e10
    v = -0.04
    deck = header() + f"fix mv2 p2 move linear {v!r} 0 0\n" + dump_line(50) + bond_lines(kn, kn, 1e12, 1e12) + \
        "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    x20 = pos(frames[0][2])
    overlapping = 0
    for step, fr in frames.items():
        x2 = pos(fr[2])
        delta = x2[0] - x20[0]                       # < 0
        overlap = max(0.0, D - np.linalg.norm(x2 - pos(fr[1])))
        bond_only = -kn * GEOM.area * delta          # pushes particle 2 away (+x)
        expected = bond_only + KN_CONTACT * overlap
        f2 = force(fr[2])[0]
        assert f2 == pytest.approx(expected, rel=REL, abs=1e-12), (step, overlap)
        if overlap > 0:
            overlapping += 1
            if KN_CONTACT * overlap > 0.05 * bond_only:  # the contact term is large enough to be seen
                assert f2 != pytest.approx(bond_only, rel=REL)
    assert overlapping >= 10
    fr = frames[1000]
    ov = D - np.linalg.norm(pos(fr[2]) - pos(fr[1]))
    report("compression", delta_m=pos(fr[2])[0] - x20[0], overlap_m=ov, F_measured_N=force(fr[2])[0],
           F_bond_N=kn * GEOM.area * 0.04e-3, F_contact_N=KN_CONTACT * ov,
           F_analytic_N=kn * GEOM.area * 0.04e-3 + KN_CONTACT * ov)
    assert read_breaks(tmp_path).empty


def test_tension_break(exe, tmp_path):
    """Largest tensile force before the break = pb_ten A; break recorded (mode tension, both ids); zero force after."""
    kn, ten = 1e10, 1e5
    v = 0.02                                          # breaks after ten/kn / v / dt = 500 steps
    deck = header() + f"fix mv2 p2 move linear {v!r} 0 0\n" + dump_line(1) + bond_lines(kn, kn, ten, 1e12) + \
        "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    tensile = {s: -force(fr[2])[0] for s, fr in frames.items()}
    analytic = breaking_loads(R, R, {"pb_rmul": RMUL, "pb_ten": ten, "pb_coh": 1e12})["tension_N"]
    assert analytic == pytest.approx(ten * GEOM.area, rel=1e-12)
    peak_step = max(tensile, key=tensile.get)
    peak = tensile[peak_step]
    assert peak == pytest.approx(analytic, rel=REL)
    br = read_breaks(tmp_path)
    assert len(br) == 1
    b = br.iloc[0]
    assert b["mode"] == "tension"
    assert {int(b["id1"]), int(b["id2"])} == {1, 2}
    assert b["fn"] == pytest.approx(analytic, rel=REL)
    assert int(b["step"]) == peak_step + 1
    for s, fr in frames.items():
        if s >= int(b["step"]):
            assert np.all(force(fr[2]) == 0) and np.all(force(fr[1]) == 0), s
            assert np.all(torque(fr[2]) == 0) and np.all(torque(fr[1]) == 0), s
        else:
            assert tensile[s] > 0 or s == 0
    report("tension break", F_peak_N=peak, F_analytic_N=analytic, break_step=int(b["step"]))


def test_shear_stiffness_and_break(exe, tmp_path):
    """Pure tangential motion (no rotation): |F_s| = pb_ks A u_s, breaks in shear at |F_s| = pb_coh A."""
    ks, coh = 1e10, 1e5
    v = 0.02                                          # u_s at break = coh/ks = 1e-5 m: 500 steps
    deck = header() + f"fix mv2 p2 move linear 0 {v!r} 0\n" + dump_line(1) + bond_lines(ks, ks, 1e12, coh) + \
        "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    br = read_breaks(tmp_path)
    assert len(br) == 1
    b = br.iloc[0]
    assert b["mode"] == "shear" and {int(b["id1"]), int(b["id2"])} == {1, 2}
    bstep = int(b["step"])
    x20 = pos(frames[0][2])
    fs = {}
    for s, fr in frames.items():
        assert np.all(omega(fr[2]) == 0) and np.all(omega(fr[1]) == 0)
        d = pos(fr[2]) - pos(fr[1])
        n = d / np.linalg.norm(d)
        f2 = force(fr[2])
        ft = f2 - np.dot(f2, n) * n
        fs[s] = np.linalg.norm(ft)
        if s >= bstep:
            assert np.all(f2 == 0), s
            continue
        us = pos(fr[2])[1] - x20[1]
        if s >= 10:
            assert fs[s] == pytest.approx(ks * GEOM.area * us, rel=REL), s
            assert ft[1] < 0                          # resists the motion
    analytic = breaking_loads(R, R, {"pb_rmul": RMUL, "pb_ten": 1e12, "pb_coh": coh})["shear_N"]
    peak = max(fs.values())
    assert peak == pytest.approx(analytic, rel=REL)
    assert b["fs"] == pytest.approx(analytic, rel=REL)
    s = bstep - 1
    report("shear", ks_A_measured=fs[s] / (pos(frames[s][2])[1] - x20[1]), ks_A_analytic=ks * GEOM.area,
           Fs_peak_N=peak, Fs_analytic_N=analytic, break_step=bstep)


@pytest.mark.parametrize("pivot", ["centre", "contact"])
def test_bending_stiffness_and_break(exe, tmp_path, pivot):
    """Relative rotation about z (perpendicular to the bond): M_b = pb_kn I theta; break (mode tension) when
    sigma = M_b Rb / I reaches pb_ten, i.e. M_b = pb_ten I / Rb.

    pivot=centre: particle 2 spins about its own centre; the contact point then also slides tangentially, so the
    bond carries a shear force too, and M_b = torque_2 - r_c2 x F_2 (r_c2 = centre 2 -> contact point).
    pivot=contact: particle 2 rotates about the contact point (pure bending, no shear to first order) and the torque
    on particle 1 is -M_b directly.
    """
    kn, ten, coh = 1e12, 1e6, 1e9                     # theta at break = ten / (kn Rb) = 2.22e-3 rad
    period = 2.0
    w = 2 * math.pi / period
    px = D + S0 if pivot == "centre" else R + S0 / 2
    deck = header() + f"fix mv2 p2 move rotate {px!r} 0 0 0 0 1 {period!r}\n" + dump_line(1) + \
        bond_lines(kn, kn, ten, coh) + "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    br = read_breaks(tmp_path)
    assert len(br) == 1
    b = br.iloc[0]
    assert b["mode"] == "tension" and {int(b["id1"]), int(b["id2"])} == {1, 2}
    bstep = int(b["step"])
    mb = {}
    for s, fr in frames.items():
        if s > 0:
            assert omega(fr[2]) == pytest.approx([0, 0, w], rel=1e-12, abs=1e-12)
        if s >= bstep:
            assert np.all(force(fr[2]) == 0) and np.all(torque(fr[2]) == 0) and np.all(torque(fr[1]) == 0), s
            continue
        d = pos(fr[2]) - pos(fr[1])
        dist = np.linalg.norm(d)
        n = d / dist
        rc2 = -(R + 0.5 * (dist - D)) * n
        m_b = torque(fr[2]) - np.cross(rc2, force(fr[2]))
        mb[s] = -m_b[2]
        theta = w * s * DT
        assert abs(m_b[0]) < 1e-15 and abs(m_b[1]) < 1e-15
        if s >= 10:
            assert mb[s] == pytest.approx(kn * GEOM.inertia * theta, rel=REL), s
            if pivot == "contact":                    # torque LIGGGHTS holds on particle 1, nothing subtracted
                assert torque(fr[1])[2] == pytest.approx(kn * GEOM.inertia * theta, rel=REL), s
            else:                                     # the sliding contact point: F_s = pb_ks A (R + h) theta
                ft = np.linalg.norm(force(fr[2]) - np.dot(force(fr[2]), n) * n)
                assert ft == pytest.approx(kn * GEOM.area * (R + 0.5 * (dist - D)) * theta, rel=REL), s
    analytic = breaking_loads(R, R, {"pb_rmul": RMUL, "pb_ten": ten, "pb_coh": coh})["bending_Nm"]
    assert analytic == pytest.approx(ten * GEOM.inertia / GEOM.rb, rel=1e-12)
    peak = max(mb.values())
    assert peak == pytest.approx(analytic, rel=REL)
    s = bstep - 1
    report(f"bending ({pivot})", knI_measured=mb[s] / (w * s * DT), knI_analytic=kn * GEOM.inertia,
           Mb_peak_Nm=peak, Mb_analytic_Nm=analytic, theta_break=w * bstep * DT,
           theta_analytic=ten / (kn * GEOM.rb))


def test_twisting_stiffness_and_break(exe, tmp_path):
    """Relative rotation about the bond axis: M_t = pb_ks J theta, breaks (mode shear) at M_t = pb_coh J / Rb."""
    ks, coh = 1e12, 1e6
    period = 2.0
    w = 2 * math.pi / period
    deck = header() + f"fix mv2 p2 move rotate {D + S0!r} 0 0 1 0 0 {period!r}\n" + dump_line(1) + \
        bond_lines(ks, ks, 1e9, coh) + "run 1000\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    br = read_breaks(tmp_path)
    assert len(br) == 1
    b = br.iloc[0]
    assert b["mode"] == "shear" and {int(b["id1"]), int(b["id2"])} == {1, 2}
    bstep = int(b["step"])
    mt = {}
    for s, fr in frames.items():
        if s >= bstep:
            assert np.all(torque(fr[2]) == 0) and np.all(torque(fr[1]) == 0), s
            continue
        t2, t1 = torque(fr[2]), torque(fr[1])
        assert np.all(force(fr[2]) == 0)                # no force at all: pure twist
        np.testing.assert_allclose(t1, -t2, rtol=1e-12, atol=1e-20)
        mt[s] = -t2[0]
        if s >= 10:
            assert mt[s] == pytest.approx(ks * GEOM.polar * w * s * DT, rel=REL), s
    analytic = breaking_loads(R, R, {"pb_rmul": RMUL, "pb_ten": 1e9, "pb_coh": coh})["twist_Nm"]
    assert analytic == pytest.approx(coh * GEOM.polar / GEOM.rb, rel=1e-12)
    peak = max(mt.values())
    assert peak == pytest.approx(analytic, rel=REL)
    s = bstep - 1
    report("twist", ksJ_measured=mt[s] / (w * s * DT), ksJ_analytic=ks * GEOM.polar, Mt_peak_Nm=peak,
           Mt_analytic_Nm=analytic)


@pytest.mark.parametrize("surface_gap,bonds", [(2e-5, 0), (0.9e-5, 1), (S0, 1)])
def test_bond_forms_only_within_gap(exe, tmp_path, surface_gap, bonds):
    """A bond forms when the surface gap is <= the gap tolerance (1e-5 m), otherwise not; no bond, no force."""
    deck = header(surface_gap) + "fix mv2 p2 move linear 0.04 0 0\n" + dump_line(100) + \
        bond_lines(1e10, 1e10, 1e12, 1e12, dump_every=100) + "calib_bond list list.csv\nrun 200\n"
    _, log = run_engine(exe, tmp_path, deck)
    assert re.findall(r"^CALIB_BONDS total (\d+) cross (\d+)", log, re.M) == [(str(bonds), "0")]
    assert len(pd.read_csv(tmp_path / "list.csv")) == bonds
    f2 = force(read_dump(tmp_path / "atoms.dump")[200][2])[0]
    if bonds:
        assert f2 == pytest.approx(-1e10 * GEOM.area * 0.04 * 200 * DT, rel=REL)
    else:
        assert f2 == 0
        assert pd.read_csv(tmp_path / "bonds.csv").empty


def test_bonds_formed_once(exe, tmp_path):
    """Bonds are formed at `calib_bond create` only: further calib_run / run commands add none."""
    deck = header() + "fix mv2 p2 move linear 0.04 0 0\n" + dump_line(100) + \
        bond_lines(1e10, 1e10, 1e12, 1e12, dump_every=50) + \
        "calib_run 200 every 50\ncalib_run 200 every 50\nrun 100\ncalib_bond list list.csv\n"
    _, log = run_engine(exe, tmp_path, deck)
    assert len(re.findall(r"^CALIB_BONDS", log, re.M)) == 1
    assert [ln for ln in log.splitlines() if ln.startswith("CALIB_RUN")] == ["CALIB_RUN steps 200 reason stroke"] * 2
    assert len(pd.read_csv(tmp_path / "list.csv")) == 1
    bd = pd.read_csv(tmp_path / "bonds.csv")
    assert bd.groupby("step").size().max() == 1
    assert bd["step"].max() == 500
    # one bond's stiffness, not two, after all the runs
    f2 = force(read_dump(tmp_path / "atoms.dump")[500][2])[0]
    assert f2 == pytest.approx(-1e10 * GEOM.area * 0.04 * 500 * DT, rel=1e-6)


def test_timer_reset_counts_bond_updates_after_it(exe, tmp_path):
    """`calib_bond timer reset` (the engine bench) zeroes the account: only the 70 steps after it are counted."""
    deck = header() + "fix mv2 p2 move linear 0.04 0 0\n" + bond_lines(1e10, 1e10, 1e12, 1e12) + \
        "run 30\ncalib_bond timer reset\nrun 70\n"
    _, log = run_engine(exe, tmp_path, deck)
    (line,) = [ln.split() for ln in log.splitlines() if ln.startswith("CALIB_BOND_TIME")]
    assert float(line[4]) == 70  # one bond, 70 advancing calls (the setup call of `run` does not advance)
    assert 0 < float(line[2]) < 1


def _shear_forces(exe: str, tmp: Path, runs: str) -> dict[int, np.ndarray]:
    deck = header() + "fix mv2 p2 move linear 0 0.02 0\n" + dump_line(100) + \
        bond_lines(1e10, 1e10, 1e12, 1e12) + runs
    run_engine(exe, tmp, deck)
    return {s: force(fr[2]) for s, fr in read_dump(tmp / "atoms.dump").items()}


def test_setup_call_does_not_advance_shear(exe, tmp_path):
    """The callback also runs at each run's setup with the same step: a run split into many chunks (calib_run's
    `run N pre no`, and plain `run`s with full setup) gives the same shear force as one long run (1e-9 rel)."""
    cases = {
        "long": "run 1000\n",
        "calib_run_chunks": "calib_run 1000 every 7\n",
        "plain_run_chunks": "run 100\n" * 10,
    }
    res = {}
    for name, runs in cases.items():
        d = tmp_path / name
        d.mkdir()
        res[name] = _shear_forces(exe, d, runs)
    steps = list(range(100, 1001, 100))
    for name in ("calib_run_chunks", "plain_run_chunks"):
        for s in steps:
            assert s in res[name], (name, s)
            assert res[name][s] == pytest.approx(res["long"][s], rel=1e-9, abs=1e-18), (name, s)
    # and the shear force is the stiffness times the displacement, step for step (no extra increment per chunk)
    # (|F| rather than F_y: the contact plane turns by u_s/d0, a 1e-5 effect on F_y at 1000 steps)
    for s in steps:
        assert np.linalg.norm(res["long"][s]) == pytest.approx(1e10 * GEOM.area * 0.02 * s * DT, rel=1e-4)
    report("chunked runs", F_long_N=-res["long"][1000][1], F_calib_run_chunks_N=-res["calib_run_chunks"][1000][1],
           F_plain_chunks_N=-res["plain_run_chunks"][1000][1], F_analytic_N=1e10 * GEOM.area * 0.02 * 1000 * DT)


def test_first_setup_does_not_advance_shear_of_moving_particles(exe, tmp_path):
    """Bond formed while the particles already move (a previous run): after k steps the shear force is
    pb_ks A x (tangential displacement since formation), not pb_ks A x v (k + 1) dt."""
    v = 0.02
    deck = header() + f"fix mv2 p2 move linear 0 {v!r} 0\nrun 10\n" + dump_line(10) + \
        bond_lines(1e10, 1e10, 1e12, 1e12) + "run 100\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    y_formed = frames[10][2]["y"]
    for s in (20, 50, 110):
        us = frames[s][2]["y"] - y_formed
        assert -force(frames[s][2])[1] == pytest.approx(1e10 * GEOM.area * us, rel=1e-4), s


def test_second_create_does_not_duplicate_bonds(exe, tmp_path):
    deck = header() + "fix mv2 p2 move linear 0.04 0 0\n" + bond_lines(1e10, 1e10, 1e12, 1e12) + \
        "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e12 coh 1e12\ncalib_bond list list.csv\n" \
        "run 10\n"
    rc, log = run_engine(exe, tmp_path, deck, ok=False)
    if rc == 0:
        bl = pd.read_csv(tmp_path / "list.csv")
        assert not bl.duplicated(["id1", "id2"]).any()
    else:
        assert any(ln.startswith("ERROR:") for ln in log.splitlines())


def test_missing_atom_map_is_an_error(exe, tmp_path):
    deck = header().replace("atom_modify map array\n", "") + "fix mv2 p2 move linear 0.04 0 0\n" + \
        bond_lines(1e10, 1e10, 1e12, 1e12) + "run 10\n"
    rc, log = run_engine(exe, tmp_path, deck, ok=False)
    assert rc != 0 and any(ln.startswith("ERROR:") for ln in log.splitlines())


BAD = {
    "no_such_fix": "calib_bond create nofix gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh 1e5\n",
    "not_external": "calib_bond create mv1 gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh 1e5\n",
    "unknown_keyword": "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh 1e5 bogus 1\n",
    "missing_value": "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh\n",
    "not_a_number": "calib_bond create pb gap 1e-5 rmul 0.5 kn stiff ks 1e10 ten 1e5 coh 1e5\n",
    "missing_strength": "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5\n",
    "unknown_subcommand": "calib_bond frobnicate x\n",
    "bad_dump": "calib_bond dump bonds.csv 10\n",
    "calib_run_keyword": "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh 1e5\n"
                         "calib_run 10 every 5 bogus 1\n",
    "calib_run_force_fix": "calib_bond create pb gap 1e-5 rmul 0.5 kn 1e10 ks 1e10 ten 1e5 coh 1e5\n"
                           "calib_run 10 every 5 force nofix\n",
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_command_fails(exe, tmp_path, case):
    deck = header() + "fix mv2 p2 move linear 0.04 0 0\nfix pb all external pf/callback 1 1\n" + BAD[case] + \
        "run 10\n"
    rc, log = run_engine(exe, tmp_path, deck, ok=False)
    assert rc != 0
    errors = [ln for ln in log.splitlines() if ln.startswith("ERROR:")]
    assert errors, log[-1000:]
    assert "CALIB_BOND_TIME" not in log
