"""[contact].contact_shear_damping and [bond].bond_shear_damping: the ball-ball contact's and the bond's shear dashpot
as a fraction of the one beta_s gives (with facet_shear_damping for the blade and supports, every shear dashpot
has its own factor).

A bonded pair's shear spring drives the contact point's shear + spin mode, mass m/7; its dashpot is sized on m/2,
so the mode's damping ratio is f beta_s sqrt(3.5) and its limit (2/w)(sqrt(1 + z^2) - z). Checked: that formula;
a particle with contacts only and no contact shear dashpot keeps its normal dashpots' damping and nothing else
(the translation row of the rule's shear + spin block is sum 2 n (cn + 2 cs)/3, its spin row 2 n (2/3) cs); and the
cut deck scales the dashpot each key names and nothing else.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from calib.model import physics, simulate
from calib.stages.run import load_with_overrides
from tests.test_facet_damping import gammas
from tests.test_kicked_modes import pair_limit, pair_mode, pair_params
from tests.test_timestep import M, TINY_EXPLICIT as TINY, params


@pytest.mark.parametrize("f", [0.0, 0.5, 1.0])
def test_bond_shear_damping_scales_the_pair_modes_damping_ratio(f):
    p = {**pair_params(), "bond_shear_damping": f}
    w, z, _ = pair_mode(p, "shear + spin")
    assert z == pytest.approx(f * math.sqrt(3.5), rel=1e-6, abs=1e-12)
    assert pair_limit(p, "shear + spin") == pytest.approx(physics.damped_limit(w, f * math.sqrt(3.5)), rel=1e-6)
    assert pair_limit(p, "normal") == pytest.approx(pair_limit(pair_params(), "normal"), rel=1e-12)


def test_no_contact_shear_dashpot_leaves_the_normal_dashpots_alone():
    p = params(ball_ball_kn=5e3, ball_ball_ks=5e3)
    contact = physics.particle_springs(p)[1]
    k, c = physics.particle_modes({**p, "contact_shear_damping": 0.0}, (0, 9, 0))["shear + spin"]
    assert c == pytest.approx(np.array([[2 * 9 * contact.cn / 3 / M, 0.0], [0.0, 0.0]]), rel=1e-12, abs=1e-30)
    _, c_full = physics.particle_modes(p, (0, 9, 0))["shear + spin"]
    assert c_full[1, 1] == pytest.approx(2 * 9 * (2 / 3) * contact.cs / (0.4 * M), rel=1e-12)


def test_the_tiny_straws_limit_rises_most_without_the_contact_shear_dashpot():
    """campaigns/tiny_explicit.toml with the facet's shear dashpot off: its bulk particle's 9 contacts carry more of the
    shear damping than its 12 bonds (the contact's shear spring 5e3 N/m, the bond's pb_ks A = 393 N/m)."""
    p = {**dict(load_with_overrides(TINY, None).params), "facet_shear_damping": 0.0}
    dt = {k: physics.timestep({**p, k: 0.0})["dt_limit_s"] for k in ("contact_shear_damping", "bond_shear_damping")}
    assert dt["contact_shear_damping"] > 2 * dt["bond_shear_damping"] > 2 * physics.timestep(p)["dt_limit_s"]


def bond_betas(deck: str) -> float:
    return float(re.search(r"calib_bond create .* betas (\S+)", deck)[1])


def test_the_cut_deck_scales_only_the_dashpot_each_key_names():
    base = load_with_overrides(TINY, None)

    def deck(**values: float) -> str:
        return simulate.build_job(base.with_values({**values, "dt_s": 1e-8})).files["cut.in"]

    full, contact, bond = deck(), deck(contact_shear_damping=0.25), deck(bond_shear_damping=0.25)
    g_full, g_contact, g_bond = gammas(full), gammas(contact), gammas(bond)
    assert g_contact["gammat"][0] == pytest.approx(0.25 * g_full["gammat"][0], rel=1e-12)   # ball-ball
    assert g_contact["gammat"][1:] == g_full["gammat"][1:] and g_contact["gamman"] == g_full["gamman"]
    assert bond_betas(contact) == bond_betas(full) == base.params["beta_s"]
    assert bond_betas(bond) == pytest.approx(0.25 * base.params["beta_s"], rel=1e-12)
    assert g_bond == g_full


def test_implicit_bond_shear_dashpots_leave_the_rule_as_if_they_were_absent():
    """pb_dashpot = "implicit": each atom's own part D of its bond shear dashpots offsets their worst case 2 D in
    the explicit bound (docs/physics.md), so the rule's limit is that of the same straw with bond_shear_damping 0;
    on the tiny straw with the facet's shear dashpot off, 234 ns against 171 ns explicit."""
    p = {**dict(load_with_overrides(TINY, None).params), "facet_shear_damping": 0.0}
    implicit = physics.timestep({**p, "pb_dashpot": "implicit"})["dt_limit_s"]
    assert implicit == physics.timestep({**p, "bond_shear_damping": 0.0})["dt_limit_s"]
    assert implicit == pytest.approx(234e-9, rel=0.01) and physics.timestep(p)["dt_limit_s"] == pytest.approx(
        171e-9, rel=0.01)


@pytest.mark.engine
@pytest.mark.slow
def test_tiny_straw_cuts_alike_with_implicit_bond_shear_dashpots_at_their_longer_step(tmp_path):
    """campaigns/tiny_explicit.toml (6 mm, packing 1): today's explicit dashpots against implicit bond shear
    dashpots without the facet's shear dashpot, each at its automatic dt (0.8 x 141 ns and 0.8 x 234 ns): F_max within 1 %
    (+0.14 % measured; the 10-packing comparison is `make bench-run-implicit`), 1.6 x fewer steps per mm of stroke
    (this packing severs later with them: 12 % fewer steps in all). The atoms' dashpot matrices formed every 16
    steps (implicit_every's default) or every step cut alike: F_max within 0.1 % (0.016 % at most on 15 tiny runs,
    docs/data/bench_run_spin/README.md)."""
    from calib.run import run_jobs

    base = load_with_overrides(TINY, None)
    imp = base.with_values({"pb_dashpot": "implicit", "facet_shear_damping": 0.0})
    specs = [base, imp, imp.with_values({"implicit_every": 1})]
    report = run_jobs([simulate.build_job(s) for s in specs], tmp_path / "store", n_jobs=2, quiet=True)
    assert (report.rows["status"] != "failed").all(), report.rows
    today, implicit, every_step = report.summaries
    assert implicit["f_max_N"] == pytest.approx(today["f_max_N"], rel=0.01)
    assert implicit["f_max_N"] == pytest.approx(every_step["f_max_N"], rel=0.001)
    assert implicit["dt_s"] == pytest.approx(0.8 * 234e-9, rel=0.01) and today["dt_s"] == pytest.approx(
        0.8 * 141e-9, rel=0.01)
    assert implicit["steps_full_stroke"] < 0.65 * today["steps_full_stroke"]
