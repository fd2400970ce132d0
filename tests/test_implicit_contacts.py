"""Implicit ball-ball contact shear dashpots ([contact].contact_dashpot = "implicit", with [bond].pb_dashpot =
"implicit"), against the exact linear algebra and the timestep rule, on the real engine.

LIGGGHTS' pair gran (hooke/stiffness, tangential history) gives a sticking contact the tangential dashpot
-gammat meff v_t at the contact point (contact radii R - dn/2) and a sliding one none. With contacts implicit the
engine adds every sticking contact's dashpot to the matrix C of the implicit solve (M + dt C) z = F, F' = M z, as
it does a bond's shear dashpot, every step; the Jacobi sweeps pass over the contacts too.

Checked: (1) three overlapping balls in a row (bonds without dashpots hold them), a uniform force on each, run 0:
the engine's F' equals the Jacobi iteration built here from the contacts' analytic dashpot and geometry; (2) two
such balls kicked sideways (the contact's shear + spin mode, damping ratio 3): with the explicit contact dashpot
bounded at 0.97 x and diverging at 1.03 x its damped limit; implicit, bounded at 0.97 x the undamped 2/w (6 x
further) and diverging at 1.03 x it.
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from calib.model import physics
from tests.test_implicit_sweeps import N_BALLS, forces_after_setup, jacobi, row_of_balls, skew
from tests.test_kicked_modes import PB_K, grew
from tests.test_timestep import D, M, R, bounded


def settled(rel: np.ndarray) -> bool:
    """Bounded by the kick and down to 1 % of it at the end (the balls' undamped normal oscillation, set off by the
    overlap, leaves a shear residue of 0.3-0.6 % of the kick at any dt)."""
    return bool(np.isfinite(rel).all() and np.abs(rel).max() <= rel[0] and np.abs(rel[-20:]).max() < 1e-2 * rel[0])

OVERLAP = 1e-9   # m: the balls' overlap as placed (the contact acts; the bonds form at that distance)
KC = 5000.0      # N/m: ball-ball kn = kt
FORCE = (0.0, 2e-3, 1e-3)
DT = 2e-6


def contact_lines(gammat: float) -> str:
    """Ball-ball contacts KC with a tangential dashpot gammat (per effective mass), no normal dashpot."""
    return f"""\
pair_style gran model hooke/stiffness tangential history
pair_coeff * *
fix m1 all property/global kn peratomtypepair 1 {KC!r}
fix m2 all property/global kt peratomtypepair 1 {KC!r}
fix m3 all property/global gamman peratomtypepair 1 0
fix m4 all property/global gammat peratomtypepair 1 {gammat!r}
fix m5 all property/global coefficientFriction peratomtypepair 1 0.35"""


def contact_flag(gammat: float) -> str:
    return f" contacts 1 ckn {KC!r} ckt {KC!r} cgn 0 cgt {gammat!r} cmu 0.35"


def chain_system(gammat: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, dt C) of the row of balls on (v, w) per ball: contact k joins balls k, k+1 along x at the contact radii
    a = R - dn/2, cs = gammat m/2; C = sum over the contacts of [P_i, -P_j]^T cs Pt [P_i, -P_j], P = [I, -a [n]x]."""
    n = np.array([1.0, 0.0, 0.0])
    pt = np.eye(3) - np.outer(n, n)
    size = 6 * N_BALLS
    c = np.zeros((size, size))
    a = R - OVERLAP / 2
    for k in range(N_BALLS - 1):
        rows = np.zeros((3, size))
        rows[:, 6 * k:6 * k + 3], rows[:, 6 * k + 3:6 * k + 6] = -np.eye(3), a * skew(n)
        rows[:, 6 * k + 6:6 * k + 9], rows[:, 6 * k + 9:6 * k + 12] = np.eye(3), a * skew(n)
        c += rows.T @ (gammat * M / 2 * pt) @ rows
    inertia = 0.4 * M * R * R
    return np.diag(np.tile([M, M, M, inertia, inertia, inertia], N_BALLS)), dt * c


def run_deck(exe: str, tmp: Path, deck: str) -> str:
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "in.deck").write_text(deck)
    res = subprocess.run([exe, "-in", "in.deck"], cwd=tmp, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return res.stdout


def engine_forces(exe: str, tmp: Path, gammat: float, sweeps: int) -> np.ndarray:
    return forces_after_setup(exe, tmp, row_of_balls(N_BALLS, D - OVERLAP) + f"""\
{contact_lines(gammat)}
timestep {DT!r}
fix integr all nve/sphere
fix push all addforce {FORCE[0]!r} {FORCE[1]!r} {FORCE[2]!r}
fix pb all external pf/callback 1 1
calib_bond create pb gap 1e-5 rmul 0.5 kn {PB_K!r} ks {PB_K!r} ten 1e12 coh 1e12 betan 0 betas 0 \
implicit 1 sweeps {sweeps}{contact_flag(gammat)}
""")


GAMMAT = 4e5  # 1/s: dt cs / m = 0.4 at DT, the own block alone then cuts the force by a fifth


@pytest.mark.engine
@pytest.mark.parametrize("sweeps", [0, 1, 3])
def test_engine_contact_dashpots_are_the_jacobi_iteration(exe, tmp_path, sweeps):
    mass, dtc = chain_system(GAMMAT, DT)
    f = np.tile([*FORCE, 0.0, 0.0, 0.0], N_BALLS)
    f[0] -= KC * OVERLAP  # the contacts' normal springs push the end balls outwards
    f[6 * (N_BALLS - 1)] += KC * OVERLAP
    expected = jacobi(mass, dtc, f, sweeps)
    assert np.abs(expected - f).max() > 0.1 * np.abs(f).max() if sweeps == 0 else True
    got = engine_forces(exe, tmp_path, GAMMAT, sweeps)
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-6 * np.abs(expected).max())


def pair_mode(gammat: float) -> tuple[float, float]:
    """(w, z) of the two balls' shear + spin mode: the bond's shear spring (its dashpot off) and the contact's kt in
    parallel on the contact point's mass m/7, the contact's dashpot gammat m/2."""
    area = math.pi * (0.5 * R) ** 2
    m7 = physics.shear_mode_mass(M, R, M, R)
    w = math.sqrt((PB_K * area + KC) / m7)
    return w, gammat * M / 2 / (2 * m7 * w)


Z = 3.0  # the mode's damping ratio: the explicit limit is (sqrt(10) - 3) = 0.16 of the undamped 2/w


def kicked(exe: str, tmp: Path, dt: float, implicit: bool, sweeps: int = 0, steps: int = 4000,
           v0: float = 1e-6) -> np.ndarray:
    gammat = Z / pair_mode(1.0)[1]  # z is linear in gammat
    flag = f" implicit 1 sweeps {sweeps}{contact_flag(gammat)}" if implicit else ""
    # v0 = 1e-6 m/s: the contact's shear spring force stays 1e-3 of its friction limit (it sticks)
    deck = row_of_balls(2, D - OVERLAP) + f"""\
{contact_lines(gammat)}
timestep {dt!r}
fix integr all nve/sphere
fix pb all external pf/callback 1 1
calib_bond create pb gap 1e-5 rmul 0.5 kn {PB_K!r} ks {PB_K!r} ten 1e12 coh 1e12 betan 0 betas 0{flag}
group two id 2
velocity two set 0 {v0!r} 0 units box
variable rel equal vy[2]-vy[1]-{R!r}*(omegaz[1]+omegaz[2])
thermo_style custom step v_rel
thermo_modify format float %.12g
thermo 10
run {steps}
"""
    out = run_deck(exe, tmp, deck)
    rel = np.array([float(v) for v in re.findall(r"^\s*\d+\s+(\S+)\s*$", out, re.M)])
    assert len(rel) == steps // 10 + 1 and rel[0] == pytest.approx(v0)
    return rel


@pytest.mark.engine
def test_explicit_contact_dashpot_follows_the_damped_limit(exe, tmp_path):
    w, z = pair_mode(Z / pair_mode(1.0)[1])
    assert z == pytest.approx(Z)
    limit = physics.damped_limit(w, z)
    assert bounded(kicked(exe, tmp_path / "below", 0.97 * limit, False))
    assert grew(kicked(exe, tmp_path / "above", 1.03 * limit, False))


@pytest.mark.engine
@pytest.mark.parametrize("sweeps", [0, 2])
def test_implicit_contact_dashpot_frees_the_mode_up_to_its_spring(exe, tmp_path, sweeps):
    w, z = pair_mode(Z / pair_mode(1.0)[1])
    assert 2 / w > 6 * physics.damped_limit(w, z)
    assert settled(kicked(exe, tmp_path / "below", 0.97 * 2 / w, True, sweeps, steps=8000))
    if sweeps == 0:  # J >= 1: the rule is a lower bound (tests/test_kicked_modes.py)
        # above the limit the mode grows about x10 per 1000 steps until the contact slides: from a 100 x smaller
        # kick it has room to grow 100 x while it sticks
        assert grew(kicked(exe, tmp_path / "above", 1.03 * 2 / w, True, sweeps, steps=6000, v0=1e-8))


def test_implicit_contact_dashpots_drop_out_of_the_rule():
    from tests.test_timestep import params
    base = params(pb_kn=PB_K, pb_ks=PB_K, pb_dashpot="implicit")
    explicit = physics.particle_springs(base)[1]
    implicit = physics.particle_springs({**base, "contact_dashpot": "implicit"})[1]
    assert explicit.cs > 0 and implicit.cs == 0
    assert (implicit.kn, implicit.ks, implicit.cn) == (explicit.kn, explicit.ks, explicit.cn)


def test_the_cut_deck_hands_the_pairs_own_contact_to_the_engine_only_when_set():
    """contact_dashpot = "implicit" reaches calib_bond as `contacts 1` with the very kn, kt, gamman, gammat and
    friction the deck gives pair gran (type 1-1), the automatic dt grows as the rule says, and without implicit
    bond dashpots it is refused."""
    from calib.errors import SpecError
    from calib.model import simulate, spec
    from calib.stages.run import load_with_overrides
    from tests.test_timestep import TINY

    base = load_with_overrides(TINY, None).with_values({"pb_dashpot": "implicit", "implicit_sweeps": 2})
    decks = {c: simulate.build_job(base.with_values({"contact_dashpot": c})).files["cut.in"]
             for c in ("explicit", "implicit")}
    bond = {c: re.search(r"^calib_bond create .*$", deck, re.M)[0] for c, deck in decks.items()}
    tail = bond["implicit"].removeprefix(bond["explicit"])
    m = re.fullmatch(r" contacts 1 ckn (\S+) ckt (\S+) cgn (\S+) cgt (\S+) cmu (\S+)", tail)
    assert m, tail
    deck = decks["implicit"]
    first = {name: float(re.search(rf"^fix m\d all property/global {name} peratomtypepair 2 (\S+)", deck, re.M)[1])
             for name in ("kn", "kt", "gamman", "gammat", "coefficientFriction")}
    assert [float(v) for v in m.groups()] == pytest.approx(list(first.values()), rel=1e-11)
    dt = {c: float(re.search(r"^timestep (\S+)", d, re.M)[1]) for c, d in decks.items()}
    limits = {c: physics.timestep(simulate.stiffest_bond_params(base.with_values({"contact_dashpot": c}).params))
              for c in decks}
    assert dt["implicit"] == pytest.approx(limits["implicit"]["dt_s"]) and dt["implicit"] > dt["explicit"]
    assert spec.defaults()["contact_dashpot"] == "explicit"
    with pytest.raises(SpecError, match=r"contact_dashpot = 'implicit' needs \[bond\]\.pb_dashpot = 'implicit'"):
        spec.from_mapping({"contact": {"contact_dashpot": "implicit"}})
    with pytest.raises(SpecError, match=r"\[contact\]\.contact_dashpot must be 'explicit' or 'implicit'"):
        spec.from_mapping({"contact": {"contact_dashpot": "exact"}})
