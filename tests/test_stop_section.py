"""The post-sever stop and the cropped straw section, on the real engine (tiny straw, campaigns/tiny.toml)."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.errors import SpecError
from calib.model import simulate, spec
from calib.model.pack import make_packing
from calib.run import run_jobs
from calib.run.execution import default_store

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"


def _run(s: spec.RunSpec):
    job = simulate.build_job(s)
    rep = run_jobs([job], default_store(), n_jobs=1, quiet=True)
    row = rep.rows.iloc[0]
    assert row["status"] != "failed", row["reason"]
    run_dir = Path(row["run_dir"])
    return rep.summaries[0], pd.read_csv(run_dir / "series.csv"), json.loads((run_dir / "params.json").read_text())


@pytest.fixture(scope="module")
def stop_pair():
    base = spec.load(TINY)
    full = _run(base.with_values({"post_sever_mm": 0.0, "stop_frac": 0.0}))
    short = _run(base.with_values({"post_sever_mm": 0.4, "stop_frac": 0.0}))
    return full, short


@pytest.mark.engine
def test_post_sever_stop_is_a_prefix_of_the_full_stroke(stop_pair):
    (fs, fser, _), (ss, sser, meta) = stop_pair
    assert fs["stop_reason"] == "stroke" and ss["stop_reason"] == "severed"
    assert fs["severed_at_mm"] is not None and ss["severed_at_mm"] == pytest.approx(fs["severed_at_mm"])
    # the stopped run is the full run cut short: same steps, same forces, bit for bit (one process, same deck)
    n = len(sser)
    assert n < len(fser)
    np.testing.assert_array_equal(sser[["step", "fz", "intact", "connected"]].values,
                                  fser[["step", "fz", "intact", "connected"]].values[:n])
    # it stopped at the first chunk at least post_sever steps after the first severed chunk
    first = int(sser.loc[sser["connected"] == 0, "step"].iloc[0])
    dt, speed = meta["timestep"]["dt_s"], meta["params"]["speed_m_s"]
    post = int(np.ceil(0.4e-3 / (speed * dt)))
    assert post <= ss["steps"] - first < post + meta["every"]
    # F_max of the cut (before the sever) is the same; the full stroke only adds the jammed fragments' force
    assert ss["f_max_N"] == pytest.approx(fser["fz"].values[:n].max(), rel=1e-12)
    assert ss["f_max_N"] == pytest.approx(fs["f_max_N"]) or fs["displacement_at_f_max_mm"] > ss["severed_at_mm"]


def test_crop_keeps_the_centre_particles_of_the_same_packing():
    s = spec.load(TINY).with_values({"section_mm": 14.0})
    whole = make_packing(s.params)
    cut = simulate.crop_packing(whole, s.params)
    inside = np.abs(whole.x[:, 0]) <= 7e-3
    assert 0 < len(cut.radius) == inside.sum() < len(whole.radius)
    np.testing.assert_array_equal(cut.x, whole.x[inside])
    assert cut.info["particles"] == inside.sum() and cut.info["particles_whole_straw"] == len(whole.radius)
    assert simulate.crop_packing(whole, spec.load(TINY).params) is whole


@pytest.mark.engine
def test_section_run_uses_the_crop_and_its_clamps():
    s = spec.load(TINY).with_values({"section_mm": 14.0})
    job = simulate.build_job(s)
    n = int(job.files["straw.data"].splitlines()[2].split()[0])
    whole = make_packing(s.params)
    assert n == (np.abs(whole.x[:, 0]) <= 7e-3).sum()
    deck = job.files["cut.in"]
    assert "ends -0.0025 0.0025" in deck  # the band the blade cuts in: 1.5 mm + one particle
    summ, ser, _ = _run(s)
    assert summ["particles"] == n and summ["cut_complete"]


@pytest.mark.parametrize("values, field", [({"section_mm": 20.0}, "section_mm"),
                                           ({"section_mm": 11.0}, "section_mm")])
def test_bad_section_is_refused(values, field):
    with pytest.raises(SpecError, match=field):
        spec.load(TINY).with_values(values)


def test_strength_multiplier_scales_both_strengths_in_the_deck():
    s = spec.load(TINY)
    p1 = dict(s.params)
    p2 = dict(s.with_values({"pb_strength_mul": 2.5, "rind_thickness_mm": 0.5, "rind_strength_mul": 3.0}).params)
    pk = make_packing(p1)
    v1, v2 = simulate.deck_variables(p1, pk, 1.5), simulate.deck_variables(p2, pk, 1.5)
    assert v2["pb_ten"] == pytest.approx(2.5 * v1["pb_ten"]) and v2["pb_coh"] == pytest.approx(2.5 * v1["pb_coh"])
    assert v2["pb_kn"] == v1["pb_kn"] and "shell_smul 3" in v2["bond_options"]  # the rind multiplies on top
    deck = simulate.build_job(s.with_values({"pb_strength_mul": 2.5})).files["cut.in"]
    assert f" ten {2.5 * p1['pb_ten']} coh {2.5 * p1['pb_coh']} " in deck
