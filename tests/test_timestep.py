"""calib's timestep rule (calib.model.physics.timestep) against direct computations and the real engine.

1. Mode masses: a shear spring at a sphere's surface moves and spins it (1/m_mode = 1/m1 + r1^2/I1 + ...), checked
   against the eigenvalues of the 6-dof sphere on a facet and the 12-dof sphere pair (numpy); bond shear and bond
   bending on one pair do not couple into a stiffer mode.
2. Integrator: velocity Verlet with half-step dashpots, one step of M x'' = -K x - C x' as a matrix; its spectral
   radius passes 1 at calib's damped_limit / stable_dt. On the engine a single ball kicked sideways on a facet (huge
   friction so the shear spring never slides, gravity x 100 to keep it pressed) decays at 0.97 x its own limit and at
   calib's accepted limit, and diverges at 1.03 x its limit and at the rule calib used before, 0.4 sqrt(m/k).
3. The tiny straw (campaigns/tiny.toml, same packing: implicit shear dashpots, so the limit is the springs' 1028 ns)
   gives the same F_max within 1 % at the default dt and at the largest dt calib accepts.
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.decks import PREAMBLE
from calib.errors import SpecError
from calib.model import physics, simulate, spec
from calib.run import run_jobs
from calib.stages.run import load_with_overrides

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"
TINY_EXPLICIT = ROOT / "campaigns" / "tiny_explicit.toml"  # the same straw, every dashpot explicit

D, RHO = 1e-3, 243.0                       # the tiny straw's particles
KN, KS, BETA_N, BETA_S = 17662.0, 52499.0, 0.5, 1.0  # the paper's ball-facet springs and calib's damping
M = physics.particle_mass(D, RHO)
R = D / 2
I_ROT = 0.4 * M * R * R


def params(**values) -> dict:
    """Spec defaults with the ball-facet contact above (a plain dict, as simulate passes to physics.timestep)."""
    p = spec.defaults()
    p.update(particle_diameter_mm=D * 1e3, density=RHO, ball_facet_kn=KN, ball_facet_ks=KS, beta_n=BETA_N,
             beta_s=BETA_S, **values)
    return p


# ------------------------------------------------------------------------------------ 1. mode masses (numpy)


def cross(r: np.ndarray) -> np.ndarray:
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def spring_matrix(n: np.ndarray, kn: float, ks: float, arms: list[np.ndarray]) -> np.ndarray:
    """Stiffness of one contact spring on the (translation, rotation) dofs of the spheres whose centre-to-contact
    vectors are `arms` (one arm: the other side is a fixed facet); displacement of the contact point
    u = sum_i sign_i (x_i + theta_i x a_i), sign -1 for the first of two spheres."""
    local = kn * np.outer(n, n) + ks * (np.eye(3) - np.outer(n, n))
    signs = [1.0] if len(arms) == 1 else [-1.0, 1.0]
    b = np.hstack([s * np.hstack([np.eye(3), -cross(a)]) for s, a in zip(signs, arms)])
    return b.T @ local @ b


def rotation_spring(n: np.ndarray, kbend: float, ktwist: float) -> np.ndarray:
    """Bond bending and twisting springs on the relative rotation of two spheres (12 dofs)."""
    local = kbend * (np.eye(3) - np.outer(n, n)) + ktwist * np.outer(n, n)
    z = np.zeros((3, 3))
    b = np.hstack([z, -np.eye(3), z, np.eye(3)])
    return b.T @ local @ b


def frequencies2(k: np.ndarray, masses: list[tuple[float, float]]) -> np.ndarray:
    """Squared frequencies of K with sphere masses and inertias (m, I) per 6 dofs, descending."""
    mdiag = np.concatenate([[m] * 3 + [i] * 3 for m, i in masses])
    s = 1 / np.sqrt(mdiag)
    return np.sort(np.linalg.eigvalsh(k * np.outer(s, s)))[::-1]


def test_shear_mode_of_a_sphere_on_a_facet_is_m_over_3_5():
    n = np.array([0.0, 0.0, 1.0])
    w2 = frequencies2(spring_matrix(n, KN, KS, [-R * n]), [(M, I_ROT)])
    m_mode = physics.shear_mode_mass(M, R)
    assert m_mode == pytest.approx(M / 3.5, rel=1e-12)
    np.testing.assert_allclose(w2[:3], [KS / m_mode, KS / m_mode, KN / M], rtol=1e-10)
    assert abs(w2[3:]).max() < 1e-6 * w2[0]


@pytest.mark.parametrize("r2_over_r1", [1.0, 0.8])
def test_shear_mode_of_two_spheres(r2_over_r1):
    """Two equal spheres: m/7 (normal: m/2); a smaller partner: the general formula."""
    r1, r2 = R, R * r2_over_r1
    m1, m2 = M, M * r2_over_r1 ** 3
    n = np.array([1.0, 0.0, 0.0])
    k = spring_matrix(n, KN, KS, [r1 * n, -r2 * n])
    w2 = frequencies2(k, [(m1, 0.4 * m1 * r1 * r1), (m2, 0.4 * m2 * r2 * r2)])
    m_mode = physics.shear_mode_mass(m1, r1, m2, r2)
    if r2_over_r1 == 1.0:
        assert m_mode == pytest.approx(M / 7, rel=1e-12)
    np.testing.assert_allclose(w2[:3], sorted([KS / m_mode, KS / m_mode, KN * (1 / m1 + 1 / m2)])[::-1], rtol=1e-10)


def test_bond_shear_and_bending_do_not_couple_into_a_stiffer_mode():
    """Bond shear (at the contact point) and bending on the same equal pair, tuned to the same frequency: the
    stiffest mode is each alone (shear: m/7; bending: relative rotation, I/2), not more."""
    n = np.array([1.0, 0.0, 0.0])
    ks = 400.0
    kbend = ks / physics.shear_mode_mass(M, R, M, R) * I_ROT / 2 * 0.999
    k = spring_matrix(n, 0.0, ks, [R * n, -R * n]) + rotation_spring(n, kbend, 0.0)
    w2 = frequencies2(k, [(M, I_ROT), (M, I_ROT)])
    assert w2[0] == pytest.approx(max(ks / physics.shear_mode_mass(M, R, M, R), 2 * kbend / I_ROT), rel=1e-9)


def test_single_facet_block_is_the_shear_mode_with_its_damping_ratio():
    """calib's particle block with one facet spring and no neighbours: w^2 = ks / (m/3.5) and the damping ratio
    beta_s sqrt(m / m_mode) = beta_s sqrt(3.5) (the dashpot was sized for the mass m)."""
    k, c = physics.particle_modes(params(), (1, 0, 0))["shear + spin"]
    w2, vec = np.linalg.eigh(k)
    u = vec[:, -1]
    assert w2[-1] == pytest.approx(3.5 * KS / M, rel=1e-12)
    assert u @ c @ u / (2 * math.sqrt(w2[-1])) == pytest.approx(BETA_S * math.sqrt(3.5), rel=1e-12)


# ------------------------------------------------------------------------------------ 2. integrator stability


def step_matrix(k: np.ndarray, c: np.ndarray, dt: float) -> np.ndarray:
    """One velocity-Verlet step with half-step dashpots, state (x, dt v_half), mass-normalised k, c:
    y+ = y - dt^2 k x - dt c y, x+ = x + y+."""
    n = len(k)
    e = np.eye(n)
    y = e - dt * c
    return np.block([[e - dt * dt * k, y], [-dt * dt * k, y]])


def radius(k, c, dt) -> float:
    return float(np.abs(np.linalg.eigvals(step_matrix(k, c, dt))).max())


def unstable_from(k, c, hi: float) -> float:
    """The dt where the step's spectral radius first exceeds 1 (bisection; 1 + 1e-7: defective unit eigenvalues)."""
    lo = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(k, c, mid) <= 1 + 1e-7 else (lo, mid)
    return hi


@pytest.mark.parametrize("zeta", [0.0, 0.5, 1.0, math.sqrt(3.5), 4.0])
def test_damped_limit_is_where_one_step_amplifies(zeta):
    w = 1.0
    k, c = np.array([[w * w]]), np.array([[2 * zeta * w]])
    limit = physics.damped_limit(w, zeta)
    assert unstable_from(k, c, 2.0) == pytest.approx(limit, rel=1e-6)
    assert physics.stable_dt(k, c) == pytest.approx(limit, rel=1e-9)
    assert radius(k, c, 0.99 * limit) <= 1 + 1e-9 < 1.01 < radius(k, c, 1.05 * limit)


@pytest.mark.parametrize("block", ["shear + spin", "normal", "counter-spin"])
@pytest.mark.parametrize("counts", [(1, 0, 0), (2, 4, 7), (0, 9, 12)])
def test_stable_dt_of_calibs_blocks_is_where_one_step_amplifies(block, counts):
    """Coupled 2 x 2 blocks (non-proportional damping) too: stable_dt is the step's exact bound."""
    k, c = physics.particle_modes(params(), counts)[block]
    limit = physics.stable_dt(k, c)
    assert unstable_from(k, c, 2 / math.sqrt(np.linalg.eigvalsh(k).max())) == pytest.approx(limit, rel=1e-5)


def floor_stl(path: Path) -> None:
    """A flat 8 x 8 mm facet pair at z = 0, normal up."""
    h = 4e-3
    lines = ["solid floor"]
    for tri in (((-h, -h, 0), (h, -h, 0), (h, h, 0)), ((-h, -h, 0), (h, h, 0), (-h, h, 0))):
        lines += ["facet normal 0 0 1", " outer loop", *(f"  vertex {x!r} {y!r} {z!r}" for x, y, z in tri),
                  " endloop", "endfacet"]
    path.write_text("\n".join([*lines, "endsolid floor"]) + "\n")


def kicked_ball(exe: str, tmp: Path, dt: float, steps: int = 2000, v0: float = 1e-3,
                shear_damping: float = 1.0, direction: str = "x", g: float = 1000.0) -> np.ndarray:
    """Slip velocity vx - R wy of the contact point of a ball kicked along x on a facet (direction "z": its normal
    velocity vz, kicked along the normal), every 10 steps; the shear dashpot is shear_damping x beta_s's (calib's
    facet_shear_damping)."""
    tmp.mkdir(parents=True, exist_ok=True)
    floor_stl(tmp / "floor.stl")
    mu = 1000.0  # a 100 x gravity presses the ball; mu g m = 0.13 N caps a force 2500 x the kick's
    gam = physics.gamma_per_mass
    kick, slip = (f"{v0!r} 0 0", f"vx[1]-{R!r}*omegay[1]") if direction == "x" else (f"0 0 {v0!r}", "vz[1]")
    four = lambda v: " ".join([repr(v)] * 4)  # noqa: E731 - peratomtypepair 2
    deck = PREAMBLE + f"""\
region box block -0.005 0.005 -0.005 0.005 -0.005 0.005 units box
create_box 2 box
create_atoms 1 single 1e-3 -2e-3 {R - M * g / KN!r} units box
set atom * diameter {D!r} density {RHO!r}
neighbor 0.0002 bin
neigh_modify delay 0
pair_style gran model hooke/stiffness tangential history
pair_coeff * *
fix m1 all property/global kn peratomtypepair 2 {four(KN)}
fix m2 all property/global kt peratomtypepair 2 {four(KS)}
fix m3 all property/global gamman peratomtypepair 2 {four(gam(BETA_N, KN, M))}
fix m4 all property/global gammat peratomtypepair 2 {four(shear_damping * gam(BETA_S, KS, M))}
fix m5 all property/global coefficientFriction peratomtypepair 2 {four(mu)}
timestep {dt!r}
fix floor all mesh/surface file floor.stl type 2
fix walls all wall/gran model hooke/stiffness tangential history mesh n_meshes 1 meshes floor
fix integr all nve/sphere
fix grav all gravity {g!r} vector 0 0 -1
velocity all set {kick} units box
variable slip equal {slip}
thermo_style custom step v_slip
thermo_modify format float %.12g
thermo 10
run {steps}
"""
    (tmp / "ball.in").write_text(deck)
    res = subprocess.run([exe, "-in", "ball.in"], cwd=tmp, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    slip = np.array([float(v) for v in re.findall(r"^\s*\d+\s+(\S+)\s*$", res.stdout, re.M)])
    assert len(slip) == steps // 10 + 1 and slip[0] == pytest.approx(v0)
    return slip


def bounded(slip: np.ndarray) -> bool:
    return bool(np.isfinite(slip).all() and np.abs(slip).max() <= slip[0] and np.abs(slip[-20:]).max() < 1e-3 * slip[0])


def diverged(slip: np.ndarray) -> bool:
    return bool(not np.isfinite(slip).all() or np.abs(slip[-20:]).max() > 100 * slip[0])


@pytest.mark.engine
def test_kicked_ball_on_a_facet_follows_the_integrator_limit(exe, tmp_path):
    """The ball's own limit (one facet spring, shear + spin, damping ratio sqrt(3.5)) splits bounded from diverging
    on the engine within 3 %."""
    k, c = physics.particle_modes(params(), (1, 0, 0))["shear + spin"]
    own = physics.stable_dt(k, c)
    assert own == pytest.approx(physics.damped_limit(math.sqrt(KS / physics.shear_mode_mass(M, R)),
                                                     BETA_S * math.sqrt(3.5)), rel=1e-9)
    assert bounded(kicked_ball(exe, tmp_path / "below", 0.97 * own))
    assert diverged(kicked_ball(exe, tmp_path / "above", 1.03 * own))


@pytest.mark.engine
def test_kicked_ball_bounded_at_calibs_limit_diverges_at_the_old_rule(exe, tmp_path):
    limit = physics.timestep(params())["dt_limit_s"]
    assert bounded(kicked_ball(exe, tmp_path / "limit", limit))
    assert diverged(kicked_ball(exe, tmp_path / "old", 0.4 * math.sqrt(M / KS)))


def test_dt_above_the_limit_is_refused_in_one_line():
    p = params()
    limit = physics.timestep(p)["dt_limit_s"]
    assert physics.timestep({**p, "dt_s": limit})["dt_s"] == limit
    with pytest.raises(SpecError) as exc:
        physics.timestep({**p, "dt_s": 1.01 * limit})
    msg = str(exc.value)
    assert "\n" not in msg
    for part in ("[run].dt_s", "stable limit", f"{limit:.3g}", "shear + spin", "lower dt_s"):
        assert part in msg, (part, msg)
    with pytest.raises(SpecError, match=r"dt_safety.*<= 1"):
        physics.timestep({**p, "dt_safety": 1.2})


# ------------------------------------------------------------------------------------ 3. the tiny straw


@pytest.mark.engine
@pytest.mark.slow
def test_tiny_straw_f_max_same_at_default_and_largest_accepted_dt(tmp_path):
    base = load_with_overrides(TINY, None)
    ts = physics.timestep(simulate.stiffest_bond_params(dict(base.params)))
    specs = [base, base.with_values({"dt_s": ts["dt_limit_s"]})]
    report = run_jobs([simulate.build_job(s) for s in specs], tmp_path / "store", n_jobs=1, quiet=True)
    assert (report.rows["status"] != "failed").all(), report.rows
    default, largest = (s["f_max_N"] for s in report.summaries)
    assert largest == pytest.approx(default, rel=0.01)
    assert report.summaries[0]["dt_s"] < report.summaries[1]["dt_s"] == ts["dt_limit_s"]
