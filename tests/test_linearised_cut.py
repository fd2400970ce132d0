"""bench/linearised_cut.py's linearised straw against hand-built systems (no engine): a ball on a facet against
calib.model.physics' 2 x 2 shear + spin block, its normal block and the one-mode formula; a bonded pair with only
its shear dashpot (the implicit bound is the undamped 2/w, the explicit one the damped shear mode's, and both match
a dense system built here from hand-written contact-velocity rows); rigid motions against the contact map and the
assembled K; the point-to-triangle routine against dense sampling; a contact on a wedge's edge counted once per
face; and the deck parser against the rendered template."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bench import linearised_cut as lc
from calib.model import deck, physics, simulate
from calib.model.pack import Packing
from calib.stages.run import load_model

ROOT = Path(__file__).resolve().parents[1]
M, R = 1.2e-4, 5e-4  # a 1 mm ball's mass (kg) and radius (m)
NO_TURNS = lc.Turns(np.empty(0, int), np.empty(0, int), np.empty((0, 3)), np.empty(0), np.empty(0))


def springs(i, j, n, ai, aj, kn, ks, cn, cs, bond=False) -> lc.Springs:
    arr = lambda v: np.atleast_1d(np.asarray(v, float))  # noqa: E731
    n = np.atleast_2d(np.asarray(n, float))
    return lc.Springs(np.atleast_1d(i), np.atleast_1d(j), n / np.linalg.norm(n, axis=1)[:, None], arr(ai), arr(aj),
                      arr(kn), arr(ks), arr(cn), arr(cs), np.atleast_1d(np.asarray(bond, bool)))


def one_ball(normal, kn=2e4, ks=5e4, cn=0.3, cs=0.8, spin=1.0) -> lc.System:
    s = springs(0, -1, normal, R, 0.0, kn, ks, cn, cs)
    return lc.assemble(np.array([M]), np.array([R]), np.array([True]), s, NO_TURNS, spin)


@pytest.mark.parametrize("normal", [(0, 0, -1), (0.3, -0.5, 0.8)])
@pytest.mark.parametrize("spin", [1.0, 2.0])
def test_ball_on_facet_matches_the_particle_rule_blocks(normal, spin):
    kn, ks, cn, cs = 2e4, 5e4, 0.3, 0.8
    sysm = one_ball(normal, kn, ks, cn, cs, spin)
    dt, _ = lc.stable_limit(sysm, "explicit")
    inertia = spin * 0.4 * M * R * R
    scale = np.outer(*2 * [np.array([1 / math.sqrt(M), 1 / math.sqrt(inertia)])])
    block = np.array([[1.0, R], [R, R * R]])
    shear = physics.stable_dt(ks * block * scale, cs * block * scale)
    w = math.sqrt(kn / M)
    normal_dt = physics.damped_limit(w, cn / (2 * M * w))
    assert physics.stable_dt(np.array([[kn / M]]), np.array([[cn / M]])) == pytest.approx(normal_dt, rel=1e-9)
    assert dt == pytest.approx(min(shear, normal_dt), rel=1e-6)
    assert dt == pytest.approx(shear, rel=1e-6)  # the shear + spin mode limits: its dashpot acts on m/3.5
    # one shear mode with C proportional to K: the analytic one-mode limit, w^2 = ks/m_mode
    m_mode = physics.shear_mode_mass(M, R, spin=spin)
    ws = math.sqrt(ks / m_mode)
    assert dt == pytest.approx(physics.damped_limit(ws, cs / (2 * m_mode * ws)), rel=1e-6)
    assert lc.undamped_limit(sysm) == pytest.approx(2 / ws, rel=1e-9)
    assert lc.stable_limit(sysm, "implicit_contacts")[0] == pytest.approx(dt, rel=1e-9)  # facet dashpots: explicit


def test_rolling_on_a_facet_strains_no_spring():
    """A ball on a floor (n = -z) rolling along +x spins about +y at v/r: its contact point does not move."""
    sysm = one_ball((0, 0, -1))
    roll = np.array([1.0, 0, 0, 0, 1 / R, 0])
    assert np.abs(sysm.K @ roll).max() < 1e-9 * np.abs(sysm.K).max()
    skid = np.array([1.0, 0, 0, 0, -1 / R, 0])  # the opposite spin doubles the slip: k (2 v)^2
    assert skid @ (sysm.K @ skid) == pytest.approx(5e4 * 4, rel=1e-12)


def pair(r1=R, r2=0.8 * R, axis=(1.0, 0.3, -0.2), cs=0.5, turns=True) -> tuple[lc.System, dict]:
    """Two free spheres bonded along `axis`, with only the bond's shear dashpot."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    d = r1 + r2 + 1e-6
    x = np.array([np.zeros(3), d * n])
    m = np.array([M, M * (r2 / r1) ** 3])
    r = np.array([r1, r2])
    opts = {"rmul": 0.5, "kn": 2e9, "ks": 2e9, "betan": 0.0, "betas": 0.0}
    b, t = lc.bond_springs(x, r, m, np.array([0]), np.array([1]), np.ones(1), opts)
    b = lc.Springs(b.i, b.j, b.n, b.ai, b.aj, b.kn, b.ks, 0 * b.cn, np.full(1, cs), b.bond)
    sysm = lc.assemble(m, r, np.array([True, True]), b, t if turns else NO_TURNS)
    return sysm, {"x": x, "n": n, "d": d, "m": m, "r": r, "springs": b, "turns": t}


def hand_rows(n: np.ndarray, ai: float, aj: float) -> np.ndarray:
    """The relative contact velocity v_j + w_j x (aj n) - v_i - w_i x (ai n) as a 3 x 12 matrix, column by column
    from unit velocities (independent of lc.contact_map)."""
    rows = np.zeros((3, 12))
    for col in range(12):
        q = np.zeros(12)
        q[col] = 1.0
        vi, wi, vj, wj = q[:3], q[3:6], q[6:9], q[9:]
        rows[:, col] = vj + np.cross(wj, aj * n) - vi - np.cross(wi, ai * n)
    return rows


def test_bonded_pair_shear_dashpot_bounds():
    cs = 0.5
    sysm, g = pair(cs=cs)
    b = g["springs"]
    n, ai, aj = g["n"], float(b.ai[0]), float(b.aj[0])
    J = hand_rows(n, ai, aj)
    nn = np.outer(n, n)
    kt = float(b.kn[0]) * nn + float(b.ks[0]) * (np.eye(3) - nn)
    G = np.zeros((3, 12))
    G[:, 3:6], G[:, 9:] = -np.eye(3), np.eye(3)
    t = g["turns"]
    K = J.T @ kt @ J + G.T @ (float(t.kt[0]) * nn + float(t.kb[0]) * (np.eye(3) - nn)) @ G
    C = J.T @ (cs * (np.eye(3) - nn)) @ J
    inertia = 0.4 * g["m"] * g["r"] ** 2
    mass = np.concatenate([[g["m"][0]] * 3, [inertia[0]] * 3, [g["m"][1]] * 3, [inertia[1]] * 3])
    s = np.outer(1 / np.sqrt(mass), 1 / np.sqrt(mass))
    assert np.allclose(sysm.K.toarray(), K, rtol=1e-9, atol=1e-12 * np.abs(K).max())
    assert np.allclose(sysm.C.toarray(), C, rtol=1e-9, atol=1e-12 * np.abs(C).max())
    D = np.zeros((12, 12))
    for side in (slice(0, 6), slice(6, 12)):
        D[side, side] = J[:, side].T @ (cs * (np.eye(3) - nn)) @ J[:, side]
    undamped = 2 / math.sqrt(np.linalg.eigvalsh(K * s).max())
    explicit, _ = lc.stable_limit(sysm, "explicit")
    implicit, _ = lc.stable_limit(sysm, "implicit")
    assert lc.undamped_limit(sysm) == pytest.approx(undamped, rel=1e-9)
    assert explicit < 0.9 * undamped
    assert explicit == pytest.approx(physics.stable_dt(K * s, C * s), rel=1e-6)
    # unequal spheres: the stiffest mode's contact points do not move opposite, so the atoms' own dashpots D
    # outweigh C/2 there and the implicit bound lies above 2/w; checked on the dense M + dt D - dt C/2 - dt^2 K/4
    top = lambda dt: np.linalg.eigvalsh((dt * (C / 2 - D) + dt * dt * K / 4) * s).max()  # noqa: E731
    assert implicit > 1.01 * undamped
    assert top(implicit) == pytest.approx(1.0, abs=1e-6) and top(implicit * (1 + 1e-4)) > 1.0


def test_implicit_pair_equal_spheres_is_the_undamped_shear_mode():
    """Equal spheres: the stiffest mode is the shear + spin mode (m/7), whose limit is 2/w whatever cs; the
    explicit limit is that mode's damped one-mode limit, zeta = cs w / (2 ks A)."""
    cs = 2.0
    sysm, g = pair(r1=R, r2=R, axis=(1, 0, 0), cs=cs, turns=False)
    ksa, a = float(g["springs"].ks[0]), g["d"] / 2  # the contact point sits mid-gap: lever arm d/2, not R
    w = math.sqrt(ksa * 2 * (1 / M + a * a / (0.4 * M * R * R)))
    assert lc.undamped_limit(sysm) == pytest.approx(2 / w, rel=1e-9)
    assert lc.stable_limit(sysm, "implicit")[0] == pytest.approx(2 / w, rel=1e-6)
    assert lc.stable_limit(sysm, "explicit")[0] == pytest.approx(physics.damped_limit(w, cs * w / (2 * ksa)),
                                                                     rel=1e-6)


def test_implicit_contact_pair_is_the_undamped_shear_mode():
    """Two equal touching balls with a contact's shear spring and dashpot only (no bond): with the contacts' shear
    dashpots implicit (`implicit_contacts`) the limit is the shear + spin mode's 2/w whatever cs; implicit bond
    dashpots alone leave it explicit, at that mode's damped limit, zeta = cs w / (2 ks)."""
    ks, cs = 5e4, 2.0
    s = springs(0, 1, (0.6, 0.0, 0.8), R, -R, 0.0, ks, 0.0, cs)
    sysm = lc.assemble(np.array([M, M]), np.array([R, R]), np.array([True, True]), s, NO_TURNS)
    w = math.sqrt(ks * 2 * (1 / M + R * R / (0.4 * M * R * R)))  # relative shear of the contact point, m/7
    damped = physics.damped_limit(w, cs * w / (2 * ks))
    assert lc.undamped_limit(sysm) == pytest.approx(2 / w, rel=1e-9)
    assert lc.stable_limit(sysm, "implicit_contacts")[0] == pytest.approx(2 / w, rel=1e-6)
    assert lc.stable_limit(sysm, "implicit")[0] == pytest.approx(damped, rel=1e-6)
    assert lc.stable_limit(sysm, "explicit")[0] == pytest.approx(damped, rel=1e-6)
    J = hand_rows(s.n[0], R, -R)
    nt = np.eye(3) - np.outer(s.n[0], s.n[0])
    assert sysm.D.nnz == 0 or np.abs(sysm.D.toarray()).max() == 0
    assert np.allclose(sysm.Dc.toarray()[:6, :6], cs * J[:, :6].T @ nt @ J[:, :6])


def test_own_shear_is_each_atoms_part():
    """D of a pair: each atom's block is cs P^T (I - n n^T) P with its own offset, and C/2 - D <= 0 (the implicit
    dashpots' worst case C = 2 D)."""
    sysm, g = pair()
    D, C = sysm.D.toarray(), sysm.C.toarray()
    J = hand_rows(g["n"], float(g["springs"].ai[0]), float(g["springs"].aj[0]))
    nt = np.eye(3) - np.outer(g["n"], g["n"])
    assert np.allclose(D[:6, :6], 0.5 * J[:, :6].T @ nt @ J[:, :6])  # cs = 0.5
    assert np.allclose(D[6:, 6:], 0.5 * J[:, 6:].T @ nt @ J[:, 6:])
    assert np.abs(D[:6, 6:]).max() == 0
    assert np.linalg.eigvalsh(C / 2 - D).max() < 1e-12 * np.abs(C).max()


def test_rigid_motion_moves_no_bond_contact_point():
    """Unequal spheres: the bond's two contact points (a_i = (d + dr)/2, a_j = -(d - dr)/2) are one point, so a rigid
    rotation about the midpoint (or any point) and a translation give no relative contact velocity, and K (springs,
    bending, twist) does not see them."""
    sysm, g = pair(r1=R, r2=0.6 * R)
    b = g["springs"]
    J = lc.contact_map(b)[0]
    assert np.allclose(J, hand_rows(g["n"], float(b.ai[0]), float(b.aj[0])))
    rng = np.random.default_rng(3)
    centre = 0.5 * (g["x"][0] + g["x"][1])
    K = sysm.K.toarray()
    for _ in range(3):
        omega, vel = rng.normal(size=3), rng.normal(size=3)
        q = np.concatenate([vel + np.cross(omega, g["x"][0] - centre), omega,
                            vel + np.cross(omega, g["x"][1] - centre), omega])
        assert np.abs(J @ q).max() < 1e-12 * np.abs(q).max()
        assert np.abs(K @ q).max() < 1e-9 * np.abs(K).max() * np.abs(q).max() * R
    spin_apart = np.concatenate([np.zeros(3), g["n"], np.zeros(3), -g["n"]])  # twist: only the twist spring
    assert spin_apart @ K @ spin_apart == pytest.approx(4 * float(g["turns"].kt[0]), rel=1e-9)


def test_clamped_atom_is_a_fixed_wall():
    """A bond to a clamped atom acts on the free one as a spring to a fixed point: same K as the pair's free block."""
    sysm, g = pair()
    fixed = lc.assemble(g["m"], g["r"], np.array([True, False]), g["springs"], g["turns"])
    assert fixed.m.shape == (6,)
    assert np.allclose(fixed.K.toarray(), sysm.K.toarray()[:6, :6])
    assert list(fixed.atom) == [0] * 6


def test_closest_point_on_triangle_against_sampling():
    rng = np.random.default_rng(7)
    tri = rng.normal(size=(3, 3))
    p = 2 * rng.normal(size=(400, 3))
    q = lc.closest_on_triangle(p, *tri)
    u, v = np.meshgrid(np.linspace(0, 1, 301), np.linspace(0, 1, 301))
    keep = u + v <= 1
    samples = tri[0] + u[keep][:, None] * (tri[1] - tri[0]) + v[keep][:, None] * (tri[2] - tri[0])
    best = np.min(np.linalg.norm(p[:, None, :] - samples[None], axis=2), axis=1)
    got = np.linalg.norm(p - q, axis=1)
    bary = np.linalg.lstsq(np.stack([tri[1] - tri[0], tri[2] - tri[0]], 1), (q - tri[0]).T, rcond=None)[0]
    assert np.all(bary > -1e-9) and np.all(bary.sum(axis=0) < 1 + 1e-9)  # on the triangle
    assert np.all(got <= best + 1e-12)
    assert np.all(got >= best - 0.02)  # the sampling's resolution


def test_edge_contact_counts_once_per_face():
    """A ball under a wedge's edge (two faces meeting along y) touches both faces at the same edge point: two facet
    springs, both along the edge normal; a ball under one face only: one."""
    tri = np.array([[[0, -1, 0], [1, -1, 1], [1, 1, 1]], [[0, -1, 0], [1, 1, 1], [0, 1, 0]],
                    [[0, -1, 0], [-1, 1, 1], [-1, -1, 1]], [[0, -1, 0], [0, 1, 0], [-1, 1, 1]]], float)
    out = np.array([1.0, 0.0, -1.0]) / math.sqrt(2)  # face x > 0's outward normal
    x = np.array([[0, 0, -0.5 * R], np.array([0.5, 0.2, 0.5]) + 0.5 * R * out])
    atoms, normals = lc.facet_contacts(x, np.full(2, R), tri)
    assert sorted(atoms.tolist()) == [0, 0, 1]
    assert np.allclose(normals[atoms == 1], -out)
    assert np.allclose(normals[atoms == 0], [0, 0, 1])


def test_deck_parser_reads_the_rendered_template():
    s = load_model(ROOT / "campaigns" / "tiny.toml")
    p = dict(s.params)
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(50, 3)) * np.array([8e-3, 3e-3, 3e-3])
    packing = Packing(x, np.full(50, 5e-4), {}, Path("."))
    var = simulate.deck_variables(p, packing, 1.5)
    var["box_walls"] = [("x", -0.02, 0.02), ("y", -0.01, 0.01), ("z", -0.015, 0.025)]
    cut = deck.render("cut.in.j2", var)
    got = lc.deck_settings(cut)
    assert got["dt"] == pytest.approx(var["dt"], rel=1e-12)
    assert got["speed"] == pytest.approx(p["speed_m_s"])
    assert got["nsteps"] == var["nsteps"]
    half = var["half_length"] - var["clamp_m"]
    assert got["clamp"] == pytest.approx((-half, half))
    assert got["kn"] == (var["kn_bb"], var["kn_bf"]) and got["kt"] == (var["ks_bb"], var["ks_bf"])
    assert got["gamman"] == pytest.approx((var["gn_bb"], var["gn_bf"]))
    assert got["gammat"] == pytest.approx((var["gs_bb"], var["gs_bf"]))
    assert got["planes"] == [(0, -0.02), (0, 0.02), (1, -0.01), (1, 0.01), (2, -0.015), (2, 0.025)]
    assert got["bond"]["kn"] == pytest.approx(var["pb_kn"]) and got["bond"]["betas"] == pytest.approx(var["beta_s"])
    snap = lc.snapshot_deck(cut, 100)
    lines = snap.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("calib_run "))
    assert lines[k - 1] == "calib_bond dump bonds_snap.csv every 100"
    assert lines[k - 3].startswith("dump snap all custom 100 snap_*.dump id type x y z radius mass")
    assert lc.deck_settings(snap)["nsteps"] == var["nsteps"]


def test_snapshot_schedule():
    assert lc.dump_every(1000, 100, 5) == 60
    assert lc.pick(list(range(0, 1001, 60)), 100, 5) == [120, 360, 540, 720, 960]
    assert lc.pick([0, 60], 100, 5) == []
