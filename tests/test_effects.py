"""The effect library's signatures: what each effect does to the deck (the rendered `calib_bond create` line) and,
for the rind, how many bonds its shell selects on real carved packings at every value of the declared range."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from calib import effects
from calib.effects import rind
from calib.errors import SpecError
from calib.model import simulate, spec
from calib.model.pack import Packing, make_packing

TINY = {"diameter_mm": 6.0, "length_mm": 16.0, "particle_diameter_mm": 1.0, "section_mm": 0.0}
PAPER = {"diameter_mm": 15.0, "length_mm": 20.0, "particle_diameter_mm": 1.8, "section_mm": 0.0}


def bond_line(values) -> dict[str, float]:
    """The keyword values of the rendered `calib_bond create` line of the tiny straw with `values`."""
    s = spec.load("campaigns/tiny.toml").with_values(values)
    line = next(ln for ln in simulate.build_job(s).files["cut.in"].splitlines() if ln.startswith("calib_bond create"))
    w = line.split()[3:]
    return {w[k]: float(w[k + 1]) for k in range(0, len(w), 2)}


@pytest.fixture(scope="module")
def base():
    return bond_line({})


# ------------------------------------------------------------------ rind: bonds selected on real packings
def bond_midpoint_radii(pk: Packing, p) -> np.ndarray:
    """Radius (mm) from the straw axis of every bond midpoint, bonds formed as the engine forms them (surface gap
    <= gap x dp)."""
    gap = p["gap"] * p["particle_diameter_mm"] * 1e-3
    pairs = cKDTree(pk.x).query_pairs(2 * pk.radius.max() + gap, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    ok = np.linalg.norm(pk.x[j] - pk.x[i], axis=1) - pk.radius[i] - pk.radius[j] <= gap
    mid = 0.5 * (pk.x[i[ok]] + pk.x[j[ok]])
    return np.hypot(mid[:, 1], mid[:, 2]) * 1e3


@pytest.fixture(scope="module", params=["tiny", "paper"])
def packings(request):
    """(spec values, {pack_method: bond midpoint radii}): a carved packing (centres within R) and the same with
    the particles whose centres lie within one radius of the surface removed (centres within R - dp/2, as a
    grow-settle packing grown inside its wall)."""
    p = spec.defaults() | (TINY if request.param == "tiny" else PAPER)
    pk = make_packing(p | {"seed": 1})
    R, dp = p["diameter_mm"] / 2, p["particle_diameter_mm"]
    keep = np.hypot(pk.x[:, 1], pk.x[:, 2]) * 1e3 <= R - dp / 2
    walled = Packing(pk.x[keep], pk.radius[keep], pk.info, pk.folder)
    return p, {"carve": bond_midpoint_radii(pk, p), "grow-settle": bond_midpoint_radii(walled, p)}


def declared(key: str, n: int = 6) -> np.ndarray:
    _, lo, hi = effects.registry()["rind"].parameters[key]
    return np.linspace(lo, hi, n)


@pytest.mark.parametrize("key", ["rind_thickness_mm", "rind_fraction"])
def test_every_declared_rind_thickness_selects_shell_bonds(packings, key):
    p, radii = packings
    R = p["diameter_mm"] / 2
    for method, rho in radii.items():
        counts = []
        for v in declared(key):
            q = p | {"pack_method": method, "rind_thickness_mm": 0.0, "rind_fraction": 0.0, key: float(v)}
            r = rind.shell_radius_mm(q)
            t = v if key == "rind_thickness_mm" else v * p["diameter_mm"]
            r_b = R if method == "carve" else R - p["particle_diameter_mm"] / 2
            assert r == pytest.approx(max(r_b * (R - t) / R, 0.0))
            counts.append(int((rho > r).sum()))
        assert min(counts) > 0, (method, key, counts)
        assert counts == sorted(counts)  # a thicker rind never holds fewer bonds
        t_max = declared(key)[-1] * (1 if key == "rind_thickness_mm" else 2 * R)
        assert (counts[-1] == len(rho)) == (t_max >= R)  # all bonds are rind exactly when t reaches the axis


def test_wall_packing_rind_selects_what_the_straw_surface_rule_missed(packings):
    """With centres one radius inside the wall, a shell measured from the straw surface (r > R - t) holds no bond
    for t below the depth of the outermost midpoints; the scaled shell holds the outer bonds."""
    p, radii = packings
    rho = radii["grow-settle"]
    R = p["diameter_mm"] / 2
    depth = R - rho.max()  # the outermost bond midpoint's depth below the straw surface
    assert depth > 0.4 * p["particle_diameter_mm"]
    t = 0.9 * depth
    assert int((rho > R - t).sum()) == 0
    q = p | {"pack_method": "grow-settle", "rind_thickness_mm": t, "rind_fraction": 0.0}
    assert int((rho > rind.shell_radius_mm(q)).sum()) > 0


def test_rind_whole_straw_and_deck_options(base):
    assert rind.shell_radius_mm(spec.defaults() | TINY | {"rind_thickness_mm": 3.5, "rind_fraction": 0.0}) == 0.0
    b = bond_line({"rind_thickness_mm": 1.0, "rind_stiffness_mul": 2.0, "rind_strength_mul": 3.0})
    assert b["shell_r"] == pytest.approx(2.0e-3) and b["shell_kmul"] == 2.0 and b["shell_smul"] == 3.0
    assert b["ten"] == base["ten"] and b["kn"] == base["kn"]  # the pith keeps the model's bonds
    f = bond_line({"rind_fraction": 1.0 / 6, "rind_strength_mul": 3.0})
    assert f["shell_r"] == pytest.approx(2.0e-3)  # t = d/6 = 1 mm on the 6 mm straw
    g = bond_line({"rind_thickness_mm": 1.0, "rind_strength_mul": 3.0, "pack_method": "carve"})
    assert g["shell_r"] == pytest.approx(2.0e-3)
    assert "shell_r" not in base


def test_rind_thickness_and_fraction_together_are_refused():
    with pytest.raises(SpecError, match=r"rind_thickness_mm = 1 and rind_fraction = 0.1 .*set one of them"):
        bond_line({"rind_thickness_mm": 1.0, "rind_fraction": 0.1})


# ------------------------------------------------------------------ multipliers in the deck
def test_rate_uses_the_measured_loading_rate_not_the_dem_speed(base):
    on = {"rate_exponent": 0.1, "loading_rate_mm_min": 600.0}
    b = bond_line(on)
    assert b["ten"] == pytest.approx(base["ten"] * 10 ** 0.1) and b["coh"] == pytest.approx(base["coh"] * 10 ** 0.1)
    assert b["kn"] == base["kn"]
    fast = bond_line({**on, "speed_m_s": 2.0})
    slow = bond_line({**on, "speed_m_s": 0.05})
    assert fast["ten"] == slow["ten"] == b["ten"]  # the numerical blade speed does not change the material
    assert bond_line({"rate_exponent": 0.1})["ten"] == pytest.approx(base["ten"])  # at the reference 60 mm/min
    assert bond_line({"rate_exponent": 0.1, "loading_rate_mm_min": 30.0, "rate_ref_mm_min": 120.0})["ten"] == \
        pytest.approx(base["ten"] * 0.25 ** 0.1)


def test_size_effect_scales_strength_with_diameter(base):
    b = bond_line({"size_strength_exp": 0.5, "size_ref_mm": 1.5})  # tiny straw d = 6: (6/1.5)^0.5 = 2
    assert b["ten"] == pytest.approx(2 * base["ten"]) and b["coh"] == pytest.approx(2 * base["coh"])
    assert b["kn"] == base["kn"]
    assert bond_line({"size_strength_exp": -1.0, "size_ref_mm": 12.0})["ten"] == pytest.approx(2 * base["ten"])
    assert bond_line({"size_strength_exp": 1.0, "size_ref_mm": 6.0})["ten"] == pytest.approx(base["ten"])


def test_empirical_effect_is_exp_linear_in_its_covariate(base):
    v = {"empirical_x": 5.0, "empirical_ref": 3.0, "empirical_scale": 4.0}
    b = bond_line({**v, "empirical_strength_slope": 0.4, "empirical_stiffness_slope": -0.2})
    assert b["ten"] == pytest.approx(base["ten"] * math.exp(0.4 * 0.5))
    assert b["kn"] == pytest.approx(base["kn"] * math.exp(-0.2 * 0.5))
    assert bond_line({**v, "empirical_x": 3.0, "empirical_strength_slope": 0.4})["ten"] == pytest.approx(base["ten"])
    assert effects.registry()["empirical"].empirical and "empirical" not in effects.physical()


def test_moisture_and_anisotropy_in_the_deck(base):
    b = bond_line({"moisture_pct": 27.2, "moisture_strength_slope": -0.05, "moisture_stiffness_slope": -0.02})
    assert b["ten"] == pytest.approx(base["ten"] * math.exp(-0.5)) and b["kn"] == pytest.approx(base["kn"] *
                                                                                               math.exp(-0.2))
    a = bond_line({"axial_strength_mul": 3.0, "axial_stiffness_mul": 2.0})
    assert a["axial_smul"] == 3.0 and a["axial_kmul"] == 2.0 and a["ten"] == base["ten"]


def test_every_effect_is_off_at_its_off_values_and_declares_its_spec_keys():
    keys = effects.spec_keys()
    p = spec.defaults()
    for name, eff in effects.registry().items():
        assert not eff.is_on(p), name
        for k, (off, lo, hi) in eff.parameters.items():
            assert keys[k][0] == off and lo < hi and k in spec.FLAT
        for ref, key in eff.anchors.items():
            assert ref in eff.parameters and key in spec.FLAT
    assert effects.combine(p) == effects.Applied()
    assert "speed_m_s" not in keys and "rate_ref_m_s" not in keys


def test_two_rind_thicknesses_are_refused_when_the_spec_loads(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[effects]\nrind_thickness_mm = 1.0\nrind_fraction = 0.1\n")
    with pytest.raises(SpecError, match=r"s\.toml: \[effects\]: rind_thickness_mm = 1 and rind_fraction = 0\.1"):
        spec.load(path)
