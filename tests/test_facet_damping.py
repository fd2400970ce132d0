"""[contact].facet_shear_damping f: the ball-facet shear dashpot as a fraction of the one beta_s gives.

A facet's shear spring at a sphere's surface drives the contact's shear + spin mode, mass m/3.5, w^2 = 3.5 ks/m.
Its dashpot, 2 beta_s sqrt(ks m) by the translational mass as in PFC, gives that mode the damping ratio
z = f beta_s sqrt(3.5): over-damped at f = 1, and the damped step limit (2/w)(sqrt(1 + z^2) - z) is what sets a
cut's timestep. Checked: calib's limit against that formula; on the engine a ball kicked sideways on a facet with
the dashpot f x beta_s's follows the damped oscillator slip(t) = v0 e^(-z w t)(cos wd t - z w/wd sin wd t), is
bounded at 0.97 x calib's limit and diverges at 1.03 x; calib's cut deck scales the blade's and supports' shear
dashpot by f and nothing else.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from calib.model import physics, simulate
from calib.stages.run import load_model, load_with_overrides
from tests.test_timestep import BETA_S, KS, M, ROOT, TINY, bounded, diverged, kicked_ball, params


def analytic_slip(t: np.ndarray, v0: float, f: float) -> np.ndarray:
    w = math.sqrt(3.5 * KS / M)
    z = f * BETA_S * math.sqrt(3.5)
    wd = w * math.sqrt(1 - z * z)
    return v0 * np.exp(-z * w * t) * (np.cos(wd * t) - z * w / wd * np.sin(wd * t))


@pytest.mark.parametrize("f", [0.0, 0.3, 1.0])
def test_limit_of_one_facet_spring_is_the_damped_mode_formula(f):
    k, c = physics.particle_modes(params(facet_shear_damping=f), (1, 0, 0))["shear + spin"]
    w = math.sqrt(KS / (M / 3.5))
    assert physics.stable_dt(k, c) == pytest.approx(physics.damped_limit(w, f * BETA_S * math.sqrt(3.5)), rel=1e-9)


def test_less_facet_damping_raises_the_paper_straws_timestep_until_the_bulk_sets_it():
    """campaigns/bench_paper.toml: the edge particle's facet dashpots set dt at f = 1 and 0.5; at f = 0 the bulk
    particle's bond and contact dashpots do."""
    p = dict(load_model(ROOT / "campaigns" / "bench_paper.toml").params)
    ts = [physics.timestep({**p, "facet_shear_damping": f}) for f in (1.0, 0.5, 0.0)]
    assert ts[0]["dt_s"] < ts[1]["dt_s"] < ts[2]["dt_s"]
    assert [t["stiffest_spring"].split(":")[0] for t in ts] == ["ball_facet_ks", "ball_facet_ks", "ball_ball_ks"]
    bulk = physics.particle_modes({**p, "facet_shear_damping": 1.0}, physics.PARTICLES["bulk particle"])
    assert ts[2]["dt_limit_s"] == pytest.approx(physics.stable_dt(*bulk["shear + spin"]), rel=1e-12)


@pytest.mark.engine
def test_kicked_ball_follows_the_underdamped_oscillator(exe, tmp_path):
    """f = 0.2 (z = 0.37): the engine's slip matches the analytic damped oscillation within 1 % of the kick."""
    w = math.sqrt(3.5 * KS / M)
    dt, steps, v0 = 2 * math.pi / w / 2000, 4000, 1e-3
    slip = kicked_ball(exe, tmp_path, dt, steps=steps, v0=v0, shear_damping=0.2)
    t = dt * 10 * np.arange(len(slip))
    assert np.abs(slip - analytic_slip(t, v0, 0.2)).max() < 0.01 * v0
    assert np.abs(slip - analytic_slip(t, v0, 0.4)).max() > 0.05 * v0  # twice the dashpot is told apart


@pytest.mark.engine
def test_kicked_ball_bounded_below_the_limit_of_its_fraction_diverges_above(exe, tmp_path):
    f = 0.3
    k, c = physics.particle_modes(params(facet_shear_damping=f), (1, 0, 0))["shear + spin"]
    own = physics.stable_dt(k, c)
    assert own > 1.5 * physics.stable_dt(*physics.particle_modes(params(), (1, 0, 0))["shear + spin"])
    assert bounded(kicked_ball(exe, tmp_path / "below", 0.97 * own, steps=4000, shear_damping=f))
    assert diverged(kicked_ball(exe, tmp_path / "above", 1.03 * own, steps=4000, shear_damping=f))


def gammas(deck: str) -> dict[str, list[float]]:
    return {name: [float(v) for v in re.search(rf"property/global {name} peratomtypepair 2 (.+)", deck)[1].split()]
            for name in ("gamman", "gammat", "kn", "kt")}


def test_the_cut_deck_scales_only_the_facet_shear_dashpot():
    base = load_with_overrides(TINY, None)
    full, quarter = (gammas(simulate.build_job(base.with_values({"facet_shear_damping": f, "dt_s": 1e-8})
                                               ).files["cut.in"]) for f in (1.0, 0.25))
    assert quarter["gammat"][0] == full["gammat"][0]                      # ball-ball
    assert quarter["gammat"][1:] == pytest.approx([0.25 * g for g in full["gammat"][1:]], rel=1e-12)  # ball-facet
    assert quarter["gamman"] == full["gamman"] and quarter["kt"] == full["kt"] and quarter["kn"] == full["kn"]
