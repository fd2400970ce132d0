"""Stiffnesses stated as moduli (PFC 5's deformability method, calib.model.spec.MODULI) against hand formulas."""
import math
from pathlib import Path

import pytest

from calib.errors import SpecError
from calib.model import spec

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"


def _moduli(dp_mm: float) -> spec.RunSpec:
    return spec.from_mapping({"straw": {"particle_diameter_mm": dp_mm},
                              "contact": {"emod": 4e6, "kratio": 2.0, "facet_emod": 7e7, "facet_kratio": 0.5},
                              "bond": {"pb_emod": 3.6e7, "pb_kratio": 1.25}})


@pytest.mark.parametrize("dp_mm", [1.8, 0.9])
def test_stiffnesses_follow_the_deformability_formulas(dp_mm):
    s = _moduli(dp_mm)
    R = dp_mm * 1e-3 / 2
    assert s.ball_ball_kn == pytest.approx(math.pi * R**2 * 4e6 / (2 * R), rel=1e-12)   # A E*/L, L = 2R
    assert s.ball_ball_ks == pytest.approx(s.ball_ball_kn / 2.0, rel=1e-12)
    assert s.ball_facet_kn == pytest.approx(math.pi * R**2 * 7e7 / R, rel=1e-12)         # L = R
    assert s.ball_facet_ks == pytest.approx(s.ball_facet_kn / 0.5, rel=1e-12)
    assert s.pb_kn == pytest.approx(3.6e7 / (2 * R), rel=1e-12)                          # E*/L per bond area
    assert s.pb_ks == pytest.approx(s.pb_kn / 1.25, rel=1e-12)


def test_halving_the_particle_halves_contact_springs_and_doubles_bond_stiffness():
    coarse, fine = _moduli(1.8), _moduli(0.9)
    assert fine.ball_ball_kn == pytest.approx(coarse.ball_ball_kn / 2)
    assert fine.pb_kn == pytest.approx(2 * coarse.pb_kn)
    # a factor or --set that changes the particle size re-derives them
    assert coarse.with_values({"particle_diameter_mm": 0.9}).pb_kn == pytest.approx(fine.pb_kn)


def test_the_paper_bench_stiffness_as_a_modulus():
    """campaigns/bench_paper.toml: ball_ball_kn 5e3 N/m and pb_kn 2e10 Pa/m at dp 1.8 mm are E* = 2 kn/(pi R)
    = 3.537e6 Pa and E*_bond = pb_kn dp = 3.6e7 Pa."""
    s = spec.from_mapping({"straw": {"particle_diameter_mm": 1.8},
                           "contact": {"emod": 2 * 5e3 / (math.pi * 0.9e-3)}, "bond": {"pb_emod": 2e10 * 1.8e-3}})
    assert s.ball_ball_kn == pytest.approx(5e3) and s.pb_kn == pytest.approx(2e10) and s.pb_ks == pytest.approx(2e10)


def test_a_stiffness_given_with_its_modulus_is_refused():
    with pytest.raises(SpecError, match=r"\[bond\].pb_emod .* give either pb_emod or pb_kn, not both"):
        spec.from_mapping({"bond": {"pb_emod": 3.6e7, "pb_kn": 1e10}})
    with pytest.raises(SpecError, match="give either emod or ball_ball_ks"):
        _moduli(1.8).with_values({"ball_ball_ks": 1e3})
    assert spec.load(TINY).with_values({"pb_kn": 1e9}).pb_kn == 1e9  # no modulus: stiffnesses as given


def test_echoed_spec_loads_back(tmp_path):
    s = _moduli(1.3)
    (tmp_path / "spec.toml").write_text(spec.to_toml(s.params))
    back = spec.load(tmp_path / "spec.toml").params
    assert back.keys() == s.params.keys()
    for key, val in s.params.items():
        assert back[key] == (pytest.approx(val, rel=1e-12) if isinstance(val, float) else val), key
