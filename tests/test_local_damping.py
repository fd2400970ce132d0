"""PFC local damping (`calib_bond create ... local A`, spec [contact].local_damping) against the analytic free fall.

A sphere falling from rest under gravity g feels F = m g; local damping removes A |F_i| from each component against
the sign of v_i, so while it falls each component accelerates at (1 - A) g_i: v(t) = (1 - A) g t (the first half step,
taken at v = 0, is undamped: + A g dt / 2). Off (no keyword) it is free fall, v = g t.
"""
from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from tests.decks import PREAMBLE, contacts
from calib.errors import SpecError
from calib.model import engine, simulate, spec

pytestmark = pytest.mark.engine

DT = 1e-6
STEPS = 2000
G = np.array([1.0, -2.0, -3.0])  # a gravity with three non-zero components (m/s^2)


def fall(tmp_path, alpha: float | None) -> np.ndarray:
    """Velocity of a lone falling sphere after STEPS steps (engine), with local damping alpha (None: keyword off)."""
    gmag = float(np.linalg.norm(G))
    local = "" if alpha is None else f" local {alpha!r}"
    deck = PREAMBLE + f"""\
region box block -0.01 0.01 -0.01 0.01 -0.01 0.01 units box
create_box 1 box
create_atoms 1 single 0 0 0 units box
set atom * diameter 0.0018 density 243
neighbor 0.0005 bin
{contacts()}
timestep {DT!r}
fix integr all nve/sphere
fix grav all gravity {gmag!r} vector {float(G[0])!r} {float(G[1])!r} {float(G[2])!r}
fix pb all external pf/callback 1 1
calib_bond create pb gap 1e-5 rmul 0.5 kn 1e9 ks 1e9 ten 1e6 coh 1e6{local}
run {STEPS}
write_dump all custom final.dump id vx vy vz
"""
    (tmp_path / "deck.in").write_text(deck)
    with open(tmp_path / "log.txt", "w") as log:
        res = subprocess.run([str(engine.calib_lmp()), "-in", "deck.in"], cwd=tmp_path, stdout=log,
                             stderr=subprocess.STDOUT, timeout=60)
    assert res.returncode == 0, (tmp_path / "log.txt").read_text()[-1500:]
    last = (tmp_path / "final.dump").read_text().splitlines()[-1].split()
    return np.array([float(v) for v in last[1:4]])


@pytest.mark.parametrize("alpha", [0.3, 0.7])
def test_local_damping_slows_free_fall_by_one_minus_alpha(tmp_path, alpha):
    t = STEPS * DT
    v = fall(tmp_path, alpha)
    expected = (1 - alpha) * G * t + alpha * G * DT / 2
    np.testing.assert_allclose(v, expected, rtol=1e-6)


def test_no_local_damping_is_free_fall(tmp_path):
    np.testing.assert_allclose(fall(tmp_path, None), G * STEPS * DT, rtol=1e-9)


def test_deck_passes_local_damping_only_when_on():
    s = spec.load("campaigns/tiny_explicit.toml")
    off = simulate.build_job(s).files["cut.in"]
    on = simulate.build_job(s.with_values({"local_damping": 0.7})).files["cut.in"]
    line = next(ln for ln in on.splitlines() if ln.startswith("calib_bond create"))
    assert line.endswith(" local 0.7") and " local " not in off
    with pytest.raises(SpecError, match="local_damping must be below 1"):
        s.with_values({"local_damping": 1.0})
    assert math.isclose(spec.defaults()["local_damping"], 0.0)
