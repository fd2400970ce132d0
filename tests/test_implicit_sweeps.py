"""Jacobi sweeps of the implicit bond shear dashpots (pb_dashpot = "implicit", implicit_sweeps = J), against the
exact linear algebra.

With implicit shear dashpots the engine replaces every atom's whole force and torque F by F' = M z, z solving
(M + dt C) z = F (C the bond shear dashpots' matrix over all atoms). J = 0 solves each atom's own block
D = M + dt C_ii only, z = D^-1 F: a uniform force then meets the inertia M + dt C_ii, not M, and a rigid motion
is not what the atoms get. Each Jacobi sweep z <- D^-1 (F - dt C_off z) takes the error down; J -> infinity is
(M + dt C)^-1 F, under which a uniform force on a bonded chain is a uniform acceleration F/m with no spin (C is zero
on rigid motions).

Checked on the engine: a straight chain of three bonded balls, a uniform force on every ball, run 0 (the setup
call); the forces and torques LIGGGHTS then holds are F' and are compared with the same Jacobi iteration built
here from the bond's analytic dashpot (cs = 2 beta_s sqrt(m_eff ks A)) and the chain's geometry.
"""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.decks import PREAMBLE, contacts
from tests.test_kicked_modes import GAP, PB_K
from tests.test_timestep import D, M, R, RHO

N_BALLS = 3
FORCE = (0.0, 2e-3, 1e-3)  # N on every ball, across the chain (along x)
DT = 2e-6                  # s: the own block alone then cuts the force by 24 %


def skew(n: np.ndarray) -> np.ndarray:
    return np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])


def chain_system(dt: float, beta_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(M, dt C) of the chain on (v, w) per ball: bond k joins balls k, k+1 along x, contact point mid-gap,
    C = sum over the bonds of [P_i, -P_j]^T cs Pt [P_i, -P_j], P = [I, -a [n]x]."""
    n = np.array([1.0, 0.0, 0.0])
    area = math.pi * (0.5 * R) ** 2
    cs = 2 * beta_s * math.sqrt(M / 2 * PB_K * area)
    pt = np.eye(3) - np.outer(n, n)
    size = 6 * N_BALLS
    c = np.zeros((size, size))
    a = R + GAP / 2
    for k in range(N_BALLS - 1):
        rows = np.zeros((3, size))
        rows[:, 6 * k:6 * k + 3], rows[:, 6 * k + 3:6 * k + 6] = -np.eye(3), a * skew(n)      # -P_i
        rows[:, 6 * k + 6:6 * k + 9], rows[:, 6 * k + 9:6 * k + 12] = np.eye(3), a * skew(n)  # P_j, a_j = -a
        c += rows.T @ (cs * pt) @ rows
    inertia = 0.4 * M * R * R
    mass = np.diag(np.tile([M, M, M, inertia, inertia, inertia], N_BALLS))
    return mass, dt * c


def jacobi(mass: np.ndarray, dtc: np.ndarray, f: np.ndarray, sweeps: int) -> np.ndarray:
    """M z after `sweeps` Jacobi sweeps on (M + dt C) z = f from z = D^-1 f, D its 6 x 6 diagonal blocks."""
    a = mass + dtc
    d = np.zeros_like(a)
    for i in range(N_BALLS):
        d[6 * i:6 * i + 6, 6 * i:6 * i + 6] = a[6 * i:6 * i + 6, 6 * i:6 * i + 6]
    z = np.linalg.solve(d, f)
    for _ in range(sweeps):
        z = np.linalg.solve(d, f - (a - d) @ z)
    return mass @ z


def row_of_balls(n: int, spacing: float) -> str:
    """A deck's start: n balls of diameter D along x, `spacing` apart centre to centre, in a closed box."""
    atoms = "\n".join(f"create_atoms 1 single {k * spacing!r} 0 0 units box" for k in range(n))
    return PREAMBLE + f"""\
region box block -0.005 0.01 -0.005 0.005 -0.005 0.005 units box
create_box 1 box
{atoms}
set atom * diameter {D!r} density {RHO!r}
neighbor 0.0002 bin
neigh_modify delay 0
"""


def forces_after_setup(exe: str, tmp: Path, deck: str) -> np.ndarray:
    """(f, torque) of each of the N_BALLS balls LIGGGHTS holds after the setup call (run 0) of `deck`."""
    tmp.mkdir(parents=True, exist_ok=True)
    names = [f"{q}[{i + 1}]" for i in range(N_BALLS) for q in ("fx", "fy", "fz", "tqx", "tqy", "tqz")]
    variables = "\n".join(f"variable q{k} equal {name}" for k, name in enumerate(names))
    (tmp / "chain.in").write_text(deck + f"""\
{variables}
thermo_style custom step {' '.join(f'v_q{k}' for k in range(len(names)))}
thermo_modify format float %.15g
run 0
""")
    res = subprocess.run([exe, "-in", "chain.in"], cwd=tmp, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    row = re.search(r"^\s*0((?:\s+\S+){%d})\s*$" % len(names), res.stdout, re.M)
    assert row, res.stdout[-2000:]
    return np.array([float(v) for v in row.group(1).split()])


def engine_forces(exe: str, tmp: Path, sweeps: int) -> np.ndarray:
    """(f, torque) of every ball after the setup call of a chain under FORCE, implicit shear dashpots, J sweeps."""
    return forces_after_setup(exe, tmp, row_of_balls(N_BALLS, D + GAP) + f"""\
{contacts()}
timestep {DT!r}
fix integr all nve/sphere
fix push all addforce {FORCE[0]!r} {FORCE[1]!r} {FORCE[2]!r}
fix pb all external pf/callback 1 1
calib_bond create pb gap 1e-5 rmul 0.5 kn {PB_K!r} ks {PB_K!r} ten 1e12 coh 1e12 betan 0.5 betas 1.0 \
implicit 1 sweeps {sweeps}
""")


def uniform_force() -> np.ndarray:
    return np.tile([*FORCE, 0.0, 0.0, 0.0], N_BALLS)


def test_sweeps_converge_to_the_exact_solve_which_keeps_a_uniform_force():
    mass, dtc = chain_system(DT)
    f = uniform_force()
    exact = mass @ np.linalg.solve(mass + dtc, f)
    np.testing.assert_allclose(exact, f, atol=1e-12 * np.abs(f).max())  # C is zero on the rigid translation
    err = [np.abs(jacobi(mass, dtc, f, j) - f).max() / np.abs(f).max() for j in range(6)]
    assert err[0] > 0.2  # each atom's own block alone: the force is cut by its added inertia (and spins the balls)
    assert all(b < 0.6 * a for a, b in zip(err, err[1:]))  # every sweep takes the error down
    assert err[5] < 0.02


@pytest.mark.engine
@pytest.mark.parametrize("sweeps", [0, 1, 3])
def test_engine_sweeps_are_the_jacobi_iteration(exe, tmp_path, sweeps):
    mass, dtc = chain_system(DT)
    expected = jacobi(mass, dtc, uniform_force(), sweeps)
    got = engine_forces(exe, tmp_path, sweeps)
    # single-precision bond constants and geometry in the engine: 1e-6 of the largest entry
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6 * np.abs(expected).max())

