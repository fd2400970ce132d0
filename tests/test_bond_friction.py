"""The bond friction angle (PFC 5's pb_fa, `calib_bond create ... fa DEG`) against the analytic break under
compression and shear.

Particle 2 approaches particle 1 at v_c and slides past it at v_s (no rotation): the bond's normal force is
Fn = -pb_kn A v_c t (compression) and its shear force Fs = pb_ks A v_s t. The shear strength is
(pb_coh - sigma tan fa) A with sigma = Fn / A, so the bond breaks in shear at
t* = pb_coh / (pb_ks v_s - pb_kn v_c tan fa): later than at fa = 0 (t = pb_coh / (pb_ks v_s)).
"""
from __future__ import annotations

import math

import pytest

from calib.errors import SpecError
from calib.model import simulate, spec
from tests.test_bond import DT, GEOM, REL, bond_lines, header, read_breaks, run_engine

pytestmark = pytest.mark.engine

K, COH, VS, VC = 1e10, 1e5, 0.02, 0.005


def shear_under_compression(exe, tmp_path, fa: float):
    lines = bond_lines(K, K, 1e12, COH).replace(f"coh {COH!r}\n", f"coh {COH!r}" + (f" fa {fa!r}\n" if fa else "\n"))
    deck = header() + f"fix mv2 p2 move linear {-VC!r} {VS!r} 0\n" + lines + "run 1500\n"
    run_engine(exe, tmp_path, deck)
    br = read_breaks(tmp_path)
    assert len(br) == 1 and br.iloc[0]["mode"] == "shear"
    return br.iloc[0]


@pytest.mark.parametrize("fa", [0.0, 30.0, 45.0])
def test_compression_raises_the_shear_strength_by_tan_fa(exe, tmp_path, fa):
    t = math.tan(math.radians(fa))
    b = shear_under_compression(exe, tmp_path, fa)
    steps = COH / (K * VS - K * VC * t) / DT
    assert int(b["step"]) == pytest.approx(steps, rel=0.01)  # the bond axis turns by u_s / d ~ 0.007 rad
    assert b["fn"] == pytest.approx(-K * GEOM.area * VC * b["step"] * DT, rel=REL)
    assert b["fs"] == pytest.approx(COH * GEOM.area - t * b["fn"], rel=REL)  # (c - sigma tan fa) A, sigma < 0


def test_spec_key_reaches_the_deck_and_is_checked():
    s = spec.load("campaigns/tiny_explicit.toml")
    line = next(ln for ln in simulate.build_job(s.with_values({"pb_fa": 30.0})).files["cut.in"].splitlines()
                if ln.startswith("calib_bond create"))
    assert line.endswith(" fa 30.0")
    assert " fa " not in simulate.build_job(s).files["cut.in"]
    with pytest.raises(SpecError, match="pb_fa must be below 90"):
        s.with_values({"pb_fa": 90.0})
