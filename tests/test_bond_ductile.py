"""The ductile parallel bond (`calib_bond create ... duct D`, spec key [bond].pb_duct) against its analytic
elastic-perfectly-plastic law, on the real engine.

Particle 2 is driven at constant velocity v against particle 1 (held), as in tests/test_bond.py, so the bond's
displacement is u = v t exactly. A ductile bond follows F = k A u up to its strength S A (elastic limit
u_y = S / k), then carries S A while it yields, and breaks once its plastic displacement reaches D u_y, i.e. at
u = (1 + D) u_y; its fracture work is (1/2 + D) S^2 A / k. Unloading is elastic from the yielded state: the bond's
force reaches zero after moving back by u_y, leaving a permanent stretch D' u_y (D' the plastic part done).
Forces are read from LIGGGHTS' per-atom arrays (dump), independent of the bond code's output.
"""
from __future__ import annotations

import numpy as np
import pytest

from calib.errors import SpecError
from calib.model import simulate, spec
from tests.test_bond import (DT, GEOM, bond_lines, dump_line, force, header, pos, read_breaks, read_dump,
                             run_engine)

pytestmark = pytest.mark.engine

K, S, V = 1e10, 1e5, 0.02     # u_y = S / K = 1e-5 m = 500 steps of v dt = 2e-8 m
STEPS_Y = 500
TOL = 1e-5                    # per-bond constants are single precision in the kernel (6e-8)


def ductile(duct: float, ten: float, coh: float) -> str:
    return bond_lines(K, K, ten, coh).replace(f"coh {coh!r}\n", f"coh {coh!r} duct {duct!r}\n")


def pulled(exe, tmp_path, direction: str, duct: float, steps: int, back: int = 0):
    """Tensile (x) or shear (y) force on particle 2 at every step, and the break records."""
    ten, coh = (S, 1e12) if direction == "x" else (1e12, S)
    vel = f"{V!r} 0 0" if direction == "x" else f"0 {V!r} 0"
    deck = header() + f"fix mv2 p2 move linear {vel}\n" + dump_line(1) + ductile(duct, ten, coh) + f"run {steps}\n"
    if back:
        deck += "unfix mv2\nfix mv3 p2 move linear " + vel.replace(f"{V!r}", f"{-V!r}") + f"\nrun {back}\n"
    run_engine(exe, tmp_path, deck)
    frames = read_dump(tmp_path / "atoms.dump")
    f = []
    for step in sorted(frames):
        fr = frames[step]
        n = pos(fr[2]) - pos(fr[1])
        n /= np.linalg.norm(n)
        f2 = force(fr[2])
        # tension: the normal force pulling 2 back; shear: the tangential force's magnitude (the axis turns)
        f.append(-np.dot(f2, n) if direction == "x" else np.linalg.norm(f2 - np.dot(f2, n) * n))
    return np.array(f), read_breaks(tmp_path)


@pytest.mark.parametrize("direction, mode", [("x", "tension"), ("y", "shear")])
@pytest.mark.parametrize("duct", [1.0, 2.5])
def test_yields_at_its_strength_and_breaks_after_duct_elastic_limits(exe, tmp_path, direction, mode, duct):
    f, br = pulled(exe, tmp_path, direction, duct, steps=int((2 + duct) * STEPS_Y))
    strength = S * GEOM.area
    u = V * DT * np.arange(len(f))
    brk = int((1 + duct) * STEPS_Y)  # u = (1 + D) u_y
    assert len(br) == 1 and br.iloc[0]["mode"] == mode
    assert abs(int(br.iloc[0]["step"]) - brk) <= 2
    elastic = slice(1, STEPS_Y - 1)
    np.testing.assert_allclose(f[elastic], K * GEOM.area * u[elastic], rtol=2e-3 if direction == "y" else TOL)
    plastic = slice(STEPS_Y + 2, brk - 2)
    np.testing.assert_allclose(f[plastic], strength, rtol=TOL)  # carries its strength while it yields
    assert f.max() == pytest.approx(strength, rel=TOL)
    assert np.all(f[brk + 1:] == 0)
    work = np.sum(f[:-1] * np.diff(u))
    assert work == pytest.approx((0.5 + duct) * strength * S / K, rel=5e-3)  # (1/2 + D) S^2 A / k


def test_unloading_is_elastic_and_keeps_the_plastic_stretch(exe, tmp_path):
    """Stretched to 2 u_y (plastic stretch u_y, D = 3 not reached) and moved back by 2 u_y: the force falls with
    slope k A, is zero after u_y, and compresses the bond by u_y at the start position (the permanent set)."""
    f, br = pulled(exe, tmp_path, "x", 3.0, steps=2 * STEPS_Y, back=2 * STEPS_Y)
    strength = S * GEOM.area
    assert br.empty
    back = f[2 * STEPS_Y:]
    expected = strength - K * GEOM.area * V * DT * np.arange(len(back))
    np.testing.assert_allclose(back[2:-2], expected[2:-2], atol=TOL * strength)
    assert back[-1] == pytest.approx(-strength, rel=1e-3)  # compression by the plastic stretch at u = 0


def test_brittle_without_duct(exe, tmp_path):
    f, br = pulled(exe, tmp_path, "x", 0.0, steps=2 * STEPS_Y)
    assert int(br.iloc[0]["step"]) == STEPS_Y + 1 and np.all(f[STEPS_Y + 1:] == 0)


def test_spec_key_reaches_the_deck_and_is_checked():
    s = spec.load("campaigns/tiny_explicit.toml")
    line = next(ln for ln in simulate.build_job(s.with_values({"pb_duct": 2.0})).files["cut.in"].splitlines()
                if ln.startswith("calib_bond create"))
    assert line.endswith(" duct 2.0")
    assert " duct " not in simulate.build_job(s).files["cut.in"]
    with pytest.raises(SpecError, match="pb_duct"):
        s.with_values({"pb_duct": -1.0})
