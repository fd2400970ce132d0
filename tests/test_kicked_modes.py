"""The stable timestep of every scheme calib integrates, against kicked modes on the real engine.

Velocity Verlet with the dashpot on the half-step velocity u steps one mode (w, damping ratio z) as
u+ = u - dt w^2 x+ - 2 z w dt u, x+ = x + dt u: bounded while w^2 dt^2/4 + z w dt <= 1,
dt <= (2/w)(sqrt(1 + z^2) - z) (calib.model.physics.damped_limit). LIGGGHTS' contacts (pair and wall gran, computed after
nve/sphere's first half-kick and drift) and calib's explicit bond dashpot (fix external post_force) both see u.
The exact bond dashpot (pb_dashpot = "exact") relaxes u by a = exp(-2 z w dt) instead: u+ = a u - dt w^2 x+,
bounded while w^2 dt^2 <= 2 (1 + a) (calib.model.physics.exact_limit; >= sqrt(2)/w for any z). The implicit bond
shear dashpot (pb_dashpot = "implicit") takes each atom's own part at its new velocity: the pair's relative
shear + spin mode steps as u+ = ((m - dt c)/(m + dt c)) u - ..., bounded up to the undamped 2/w for any z, where
the normal mode (its dashpot explicit) keeps its own limit.

Kicked on the engine, each at 0.97 x and 1.03 x the limit calib computes for it (calib.model.physics.stable_dt on the
springs and dashpots of calib.model.physics.particle_springs, as stiffest_mode uses them): a ball pressed on a facet,
kicked along the normal (the facet's shear + spin mode: tests/test_timestep.py); two free bonded balls kicked apart
(bond normal, mass m/2) and sideways (bond shear + spin, the contact point's mass m/7), with the explicit and the
exact bond dashpot, the latter also at a damping ratio of 7.5 where it is limited by its spring alone, and both with
the spin inertia x 10 (spin_inertia_mul: the engine divides every torque by 10).
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from calib.model import physics
from tests.decks import PREAMBLE, contacts
from tests.test_timestep import (BETA_N, D, KN, M, R, RHO, bounded, diverged, floor_stl, kicked_ball, params,
                                 radius)

PB_K = 2e9  # the tiny straw's pb_kn = pb_ks (Pa/m)
GAP = 1e-6  # surface gap of the bonded pair: its contact does not act


def pair_params(beta_n: float = 0.5, beta_s: float = 1.0, dashpot: str = "explicit", spin: float = 1.0,
                sweeps: int = 0) -> dict:
    return {**params(pb_kn=PB_K, pb_ks=PB_K, pb_dashpot=dashpot, spin_inertia_mul=spin, implicit_sweeps=sweeps),
            "beta_n": beta_n, "beta_s": beta_s}


def pair_mode(p: dict, mode: str) -> tuple[float, float, physics.DampingMatrix]:
    """(w, z, mass-normalised dashpot c(dt)) of the bonded pair's normal (m/2) or shear + spin (m/7) mode, from the
    bond spring and dashpot calib's timestep rule uses."""
    m_mode = M / 2 if mode == "normal" else physics.shear_mode_mass(M, R, M, R, p["spin_inertia_mul"])

    def part(dt: float) -> tuple[float, float]:
        bond = physics.particle_springs(p, dt)[2]
        return (bond.kn, bond.cn) if mode == "normal" else (bond.ks, bond.cs)

    k, c0 = part(0.0)
    w = math.sqrt(k / m_mode)
    return w, c0 / (2 * m_mode * w), lambda dt: np.array([[part(dt)[1] / m_mode]])


def pair_limit(p: dict, mode: str) -> float:
    w, _, c = pair_mode(p, mode)
    return physics.stable_dt(np.array([[w * w]]), c)


def kicked_pair(exe: str, tmp: Path, dt: float, mode: str, p: dict, steps: int = 2000, v0: float = 1e-3,
                every: int = 10) -> np.ndarray:
    """Relative velocity of the contact point of two free bonded balls (along x), ball 2 kicked along x (normal:
    vx2 - vx1) or y (shear + spin: vy2 - vy1 - R (wz1 + wz2)), every `every` steps."""
    tmp.mkdir(parents=True, exist_ok=True)
    kick, rel = (f"{v0!r} 0 0", "vx[2]-vx[1]") if mode == "normal" else \
        (f"0 {v0!r} 0", f"vy[2]-vy[1]-{R!r}*(omegaz[1]+omegaz[2])")
    exact = {"exact": " exact 1", "implicit": " implicit 1"}.get(p["pb_dashpot"], "")
    exact += f" sweeps {p['implicit_sweeps']}" if p["pb_dashpot"] == "implicit" and p["implicit_sweeps"] else ""
    exact += f" spin {p['spin_inertia_mul']!r}" if p["spin_inertia_mul"] != 1 else ""
    deck = PREAMBLE + f"""\
region box block -0.005 0.005 -0.005 0.005 -0.005 0.005 units box
create_box 1 box
create_atoms 1 single 0 0 0 units box
create_atoms 1 single {D + GAP!r} 0 0 units box
set atom * diameter {D!r} density {RHO!r}
neighbor 0.0002 bin
neigh_modify delay 0
{contacts()}
timestep {dt!r}
fix integr all nve/sphere
fix pb all external pf/callback 1 1
calib_bond create pb gap 1e-5 rmul 0.5 kn {PB_K!r} ks {PB_K!r} ten 1e12 coh 1e12 betan {p['beta_n']!r} \
betas {p['beta_s']!r}{exact}
group two id 2
velocity two set {kick} units box
variable rel equal {rel}
thermo_style custom step v_rel
thermo_modify format float %.12g
thermo {every}
run {steps}
"""
    (tmp / "pair.in").write_text(deck)
    res = subprocess.run([exe, "-in", "pair.in"], cwd=tmp, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    rel_v = np.array([float(v) for v in re.findall(r"^\s*\d+\s+(\S+)\s*$", res.stdout, re.M)])
    assert len(rel_v) == steps // every + 1 and rel_v[0] == pytest.approx(v0)
    return rel_v


def grew(rel: np.ndarray) -> bool:
    """Diverged: a non-finite value, or 100 x the kick at some output (the pair then flies out of the box, is lost and
    reads 0)."""
    return bool(not np.isfinite(rel).all() or np.abs(rel).max() > 100 * abs(rel[0]))


def exact_step(w: float, a: float, dt: float) -> np.ndarray:
    """One step of the exact-dashpot scheme on the state (x, dt u): y+ = a y - (w dt)^2 x+, x+ = x + y."""
    h = (w * dt) ** 2
    return np.array([[1.0, 1.0], [-h, a - h]])


# ------------------------------------------------------------------------------------------ the formulas


@pytest.mark.parametrize("zeta", [0.0, 0.5, 1.87, 7.5, 50.0])
def test_exact_limit_is_where_the_exact_scheme_amplifies(zeta):
    w = 1.0
    limit = physics.exact_limit(w, zeta)
    amp = [float(np.abs(np.linalg.eigvals(exact_step(w, math.exp(-2 * zeta * w * dt), dt))).max())
           for dt in (0.99 * limit, 1.01 * limit)]
    assert amp[0] <= 1 + 1e-9 < 1.001 < amp[1]
    assert math.sqrt(2) * (1 - 1e-12) <= limit * w <= 2 * (1 + 1e-12)
    # the rule's equivalent explicit dashpot gives the same limit
    c = lambda dt: np.array([[physics.exact_dashpot(2 * zeta * w, 1.0, dt)]])  # noqa: E731
    assert physics.stable_dt(np.array([[w * w]]), c) == pytest.approx(limit, rel=1e-9)


def test_explicit_pair_limits_are_the_damped_mode_formula():
    """Bond normal: z = beta_n; bond shear + spin: the dashpot sized on m/2 acts on m/7, z = beta_s sqrt(3.5)."""
    p = pair_params()
    for mode, z in (("normal", 0.5), ("shear + spin", math.sqrt(3.5))):
        w, zeta, _ = pair_mode(p, mode)
        assert zeta == pytest.approx(z, rel=1e-6)
        assert pair_limit(p, mode) == pytest.approx(physics.damped_limit(w, zeta), rel=1e-6)
        assert pair_limit(pair_params(dashpot="exact"), mode) == pytest.approx(physics.exact_limit(w, zeta), rel=1e-6)


def test_spin_inertia_slows_the_shear_mode_as_the_formula_says():
    """Spin inertia x S: the contact point's mass 1/(2/m + 2/(0.4 S m)) (m/7 at S = 1, m/2.5 at S = 10), so w falls
    by sqrt(7/2.5) and z = beta_s sqrt(1.25); the limit grows 2.4 x. The normal mode does not change."""
    for s, mass in ((1.0, M / 7), (10.0, M / 2.5)):
        assert physics.shear_mode_mass(M, R, M, R, s) == pytest.approx(mass, rel=1e-12)
    one, ten = pair_params(), pair_params(spin=10.0)
    (w1, z1, _), (w10, z10, _) = pair_mode(one, "shear + spin"), pair_mode(ten, "shear + spin")
    assert w1 / w10 == pytest.approx(math.sqrt(7 / 2.5), rel=1e-9) and z10 == pytest.approx(math.sqrt(1.25), rel=1e-6)
    assert pair_limit(ten, "shear + spin") / pair_limit(one, "shear + spin") == pytest.approx(
        physics.damped_limit(w10, z10) / physics.damped_limit(w1, z1), rel=1e-6)
    assert pair_limit(ten, "normal") == pytest.approx(pair_limit(one, "normal"), rel=1e-12)
    # the rule's particle block sees the same spin inertia: its shear + spin limit grows with S
    k1, c1 = physics.particle_modes(one, (1, 0, 0))["shear + spin"]
    k10, c10 = physics.particle_modes(ten, (1, 0, 0))["shear + spin"]
    assert physics.stable_dt(k10, c10) > 1.5 * physics.stable_dt(k1, c1)


def test_facet_normal_limit_of_the_ball():
    k, c = physics.particle_modes(params(), (1, 0, 0))["normal"]
    w = math.sqrt(KN / M)
    assert physics.stable_dt(k, c) == pytest.approx(physics.damped_limit(w, BETA_N), rel=1e-9)
    assert radius(k, c, 0.99 * physics.stable_dt(k, c)) <= 1 + 1e-9


def test_exact_bond_dashpots_free_the_bonded_modes_of_the_rule():
    """With exact bond dashpots the rule's limit of a bond-only particle is its springs' (>= sqrt(2)/w) whatever
    beta_s; with explicit ones it falls as 1/beta_s."""
    counts = (0, 0, 12)
    for beta_s in (1.0, 4.0):
        ex = pair_params(beta_s=beta_s)
        k, c = physics.particle_modes(ex, counts)["shear + spin"]
        k_undamped = 2 / math.sqrt(np.linalg.eigvalsh(k).max())
        explicit = physics.stable_dt(k, c)
        exact = physics.stiffest_mode({**ex, "pb_dashpot": "exact", "ball_ball_kn": 1e-9, "ball_ball_ks": 1e-9,
                                       "ball_facet_kn": 1e-9, "ball_facet_ks": 1e-9})["dt_limit_s"]
        assert exact >= k_undamped / math.sqrt(2) * 0.999 > explicit * (2.5 if beta_s == 1.0 else 9)


# ------------------------------------------------------------------------------------------ on the engine


def kicked_normal_ball(exe: str, tmp: Path, dt: float, steps: int = 2000, v0: float = 1e-4) -> np.ndarray:
    """vz of a ball pressed on a facet (gravity x 10^4: overlap 7e-7 m, 2500 x the kick's amplitude) kicked along
    the normal, every 10 steps, relative to its kick."""
    return kicked_ball(exe, tmp, dt, steps=steps, v0=v0, direction="z", g=1e5)


@pytest.mark.engine
def test_kicked_ball_along_the_facet_normal_follows_the_limit(exe, tmp_path):
    k, c = physics.particle_modes(params(), (1, 0, 0))["normal"]
    own = physics.stable_dt(k, c)
    assert bounded(kicked_normal_ball(exe, tmp_path / "below", 0.97 * own))
    assert diverged(kicked_normal_ball(exe, tmp_path / "above", 1.03 * own))


CASES = [("normal", "explicit", 1.0, 1.0), ("shear + spin", "explicit", 1.0, 1.0), ("normal", "exact", 1.0, 1.0),
         ("shear + spin", "exact", 1.0, 1.0), ("shear + spin", "exact", 4.0, 1.0),
         ("shear + spin", "explicit", 1.0, 10.0), ("shear + spin", "exact", 1.0, 10.0),
         ("shear + spin", "implicit", 1.0, 1.0), ("shear + spin", "implicit", 4.0, 1.0),
         ("normal", "implicit", 1.0, 1.0)]


@pytest.mark.engine
@pytest.mark.parametrize("mode,dashpot,beta_s,spin", CASES)
def test_kicked_bonded_pair_follows_the_limit(exe, tmp_path, mode, dashpot, beta_s, spin):
    """spin = S: the engine divides the torques by S (calib_bond ... spin S), the rule uses S I."""
    p = pair_params(beta_s=beta_s, dashpot=dashpot, spin=spin)
    limit = pair_limit(p, mode)
    below = kicked_pair(exe, tmp_path / "below", 0.97 * limit, mode, p, steps=4000)
    above = kicked_pair(exe, tmp_path / "above", 1.03 * limit, mode, p, steps=4000)
    assert bounded(below), np.abs(below).max()
    assert grew(above), np.abs(above).max()


@pytest.mark.engine
@pytest.mark.parametrize("beta_s,sweeps", [(1.0, 1), (1.0, 2), (4.0, 3)])
def test_jacobi_sweeps_stay_bounded_at_the_implicit_limit(exe, tmp_path, beta_s, sweeps):
    """Jacobi sweeps over the neighbours' part of the implicit shear dashpots (implicit_sweeps) keep the pair's
    shear + spin mode bounded up to the rule's limit (its undamped 2/w): on the pair's opposite motion a sweep's
    operator has the eigenvalue -r, r = dt c/(m + dt c), and 1 - (-r)^(J+1) <= 1 + r keeps the update's inertia
    >= M + dt D. The rule is a lower bound for J >= 1 (the J = 2 pair first diverges between 1.1 and 1.2 x it)."""
    p = pair_params(beta_s=beta_s, dashpot="implicit", sweeps=sweeps)
    below = kicked_pair(exe, tmp_path, 0.97 * pair_limit(p, "shear + spin"), "shear + spin", p, steps=4000)
    assert bounded(below), np.abs(below).max()


@pytest.mark.engine
def test_exact_bond_dashpot_runs_where_the_explicit_one_diverges(exe, tmp_path):
    """Shear + spin at beta_s = 4 (z = 7.5): at 0.97 x the exact scheme's limit, 10.6 x the explicit limit, the exact
    dashpot still damps the kick out."""
    explicit, exact = pair_params(beta_s=4.0), pair_params(beta_s=4.0, dashpot="exact")
    mode = "shear + spin"
    assert pair_limit(exact, mode) > 10 * pair_limit(explicit, mode)
    dt = 0.97 * pair_limit(exact, mode)
    assert bounded(kicked_pair(exe, tmp_path / "exact", dt, mode, exact))
    assert grew(kicked_pair(exe, tmp_path / "explicit", dt, mode, explicit, steps=200, every=1))


def test_the_cut_deck_asks_for_exact_bond_dashpots_only_when_set():
    from calib.model import simulate
    from calib.stages.run import load_with_overrides
    from tests.test_timestep import TINY_EXPLICIT as TINY

    base = load_with_overrides(TINY, None)
    decks = {d: simulate.build_job(base.with_values({"pb_dashpot": d})).files["cut.in"]
             for d in ("explicit", "exact", "implicit")}
    for name, values in {"implicit1": {"pb_dashpot": "implicit", "implicit_every": 1},
                         "sweeps2": {"pb_dashpot": "implicit", "implicit_sweeps": 2},
                         "explicit_sweeps2": {"implicit_sweeps": 2}}.items():
        decks[name] = simulate.build_job(base.with_values(values)).files["cut.in"]
    bond = {d: re.search(r"^calib_bond create .*$", deck, re.M)[0] for d, deck in decks.items()}
    assert bond["exact"] == bond["explicit"] + " exact 1"
    assert bond["implicit"] == bond["explicit"] + " implicit 16"  # implicit_every's default; no sweeps
    assert bond["implicit1"] == bond["explicit"] + " implicit 1"
    assert bond["sweeps2"] == bond["explicit"] + " implicit 16 sweeps 2"
    assert bond["explicit_sweeps2"] == bond["explicit"]  # explicit dashpots: nothing to sweep
    # the rule knows: a larger automatic dt with exact bond dashpots
    assert float(re.search(r"^timestep (\S+)", decks["exact"], re.M)[1]) > \
        float(re.search(r"^timestep (\S+)", decks["explicit"], re.M)[1])


def test_pb_dashpot_takes_explicit_exact_or_implicit_only():
    from calib.errors import SpecError
    from calib.model import spec

    assert spec.defaults()["pb_dashpot"] == "explicit"
    assert spec.from_mapping({"bond": {"pb_dashpot": "exact"}}).params["pb_dashpot"] == "exact"
    assert spec.from_mapping({"bond": {"pb_dashpot": "implicit"}}).params["pb_dashpot"] == "implicit"
    with pytest.raises(SpecError, match=r"\[bond\]\.pb_dashpot must be 'explicit', 'exact' or 'implicit'"):
        spec.from_mapping({"bond": {"pb_dashpot": "backward"}})
    with pytest.raises(SpecError, match=r"local_damping"):
        spec.from_mapping({"bond": {"pb_dashpot": "implicit"}, "contact": {"local_damping": 0.5}})
    with pytest.raises(SpecError, match=r"\[bond\]\.implicit_every must be a positive integer"):
        spec.from_mapping({"bond": {"pb_dashpot": "implicit", "implicit_every": 0}})
    with pytest.raises(SpecError, match=r"\[bond\]\.implicit_sweeps must be a whole number >= 0"):
        spec.from_mapping({"bond": {"pb_dashpot": "implicit", "implicit_sweeps": -1}})


def test_the_cut_deck_scales_the_spin_inertia_only_when_set():
    """spin_inertia_mul = 3 reaches calib_bond as `spin 3`, the tiny straw's automatic dt grows by the ratio of
    the rule's limits (141 -> 272 ns: its limiting edge particle's shear + spin mode is slower), and below 1 it is
    refused."""
    from calib.errors import SpecError
    from calib.model import simulate, spec
    from calib.stages.run import load_with_overrides
    from tests.test_timestep import TINY_EXPLICIT as TINY

    base = load_with_overrides(TINY, None)
    decks = {s: simulate.build_job(base.with_values({"spin_inertia_mul": s})).files["cut.in"] for s in (1.0, 3.0)}
    bond = {s: re.search(r"^calib_bond create .*$", deck, re.M)[0] for s, deck in decks.items()}
    assert bond[3.0] == bond[1.0] + " spin 3"
    dt = {s: float(re.search(r"^timestep (\S+)", deck, re.M)[1]) for s, deck in decks.items()}
    assert dt[1.0] == pytest.approx(0.8 * 141e-9, rel=0.01) and dt[3.0] == pytest.approx(0.8 * 272e-9, rel=0.01)
    with pytest.raises(SpecError, match=r"\[run\]\.spin_inertia_mul must be >= 1"):
        spec.from_mapping({"run": {"spin_inertia_mul": 0.5}})
