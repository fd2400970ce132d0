"""Severed means cut at the blade: a tear at a clamp is not a cut (real engine, tiny straw of campaigns/tiny.toml)."""
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from calib.errors import InputError
from calib.model import simulate, spec
from calib.model.pack import Packing, make_packing
from calib.run import run_jobs
from calib.run.execution import default_store

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"


@pytest.mark.parametrize("values, band", [
    ({"type": "supports"}, 3.0),                             # supports: the 6 mm slot (> 1.5 + 1 mm)
    ({"type": "supports", "support_gap_mm": 4.0}, 2.5),      # blade half-thickness 1.5 mm + one particle
    ({"type": "anvil"}, 2.5),
    ({"type": "anvil", "size_spread": 0.2}, 2.7),            # the largest particle
])
def test_band_is_the_blade_plus_a_particle_or_the_slot(values, band):
    p = dict(spec.load(TINY).with_values(values).params)
    assert simulate.sever_band_mm(p, 1.5) == pytest.approx(band)


def test_band_reaching_the_clamps_is_refused():
    # anvil, clamps 2.4 mm from the cut, band 1.5 + 1 mm
    p = dict(spec.load(TINY).with_values({"type": "anvil", "support_gap_mm": 1.0, "clamp_mm": 5.6}).params)
    with pytest.raises(InputError, match="clamp_mm"):
        simulate.sever_band_mm(p, 1.5)


def test_deck_passes_the_band_from_the_placed_blade():
    job = simulate.build_job(spec.load(TINY).with_values({"type": "anvil"}))
    b = simulate.sever_band_mm(dict(spec.load(TINY).with_values({"type": "anvil"}).params), 1.5)
    assert f"ends {-b * 1e-3:.12g} {b * 1e-3:.12g}" in job.files["cut.in"]


def _necked(p) -> tuple[Packing, float]:
    """The tiny packing with a neck next to the right clamp: in the slab one particle wide just inside the clamp,
    only the particles within 1.2 mm of the axis are kept, so a pull tears the straw there and nowhere else."""
    pk = make_packing(p)
    x_clamp = (p["length_mm"] / 2 - p["clamp_mm"]) * 1e-3
    dp = p["particle_diameter_mm"] * 1e-3
    slab = (pk.x[:, 0] > x_clamp - 1.5 * dp) & (pk.x[:, 0] < x_clamp - 0.5 * dp)
    keep = ~slab | (np.hypot(pk.x[:, 1], pk.x[:, 2]) < 1.2e-3)
    return Packing(pk.x[keep], pk.radius[keep], {**pk.info, "particles": int(keep.sum())}, pk.folder,
                   None if pk.source is None else pk.source[keep]), x_clamp


@pytest.mark.engine
def test_tear_at_a_clamp_is_not_a_cut():
    """The blade stays above the straw while the right clamp is pulled away along the axis: the neck next to it
    breaks, the ends are disconnected (the clamp-to-clamp rule would call that severed), but every bond crossing
    the cut plane is intact, so the run is not a cut and goes on to the full stroke."""
    s = spec.load(TINY)
    p = dict(s.params)
    packing, x_clamp = _necked(p)
    job = simulate.build_job(s, packing=packing)
    deck = job.files["cut.in"]
    deck = re.sub(r"^fix mv all move/mesh mesh blade linear .*$", "fix mv all move/mesh mesh blade linear 0 0 0",
                  deck, flags=re.M)
    deck = deck.replace("fix integr free nve/sphere",
                        "group right region cl2\nfix pull right move linear 0.5 0 0\nfix integr free nve/sphere")
    dt = json.loads(job.files["params.json"])["timestep"]["dt_s"]
    nsteps = int(1e-3 / 0.5 / dt)  # the clamp moves 1 mm
    deck = re.sub(r"^calib_run \d+", f"calib_run {nsteps}", deck, flags=re.M)
    job = dataclasses.replace(job, files={**job.files, "cut.in": deck})
    rep = run_jobs([job], default_store(), n_jobs=1, quiet=True)
    row = rep.rows.iloc[0]
    assert row["status"] != "failed", row["reason"]
    summ = rep.summaries[0]
    run_dir = Path(row["run_dir"])
    breaks = pd.read_csv(run_dir / "breaks_raw.csv")
    assert len(breaks) > 0 and (breaks["x"] > x_clamp - 3e-3).all()  # torn at the neck, nowhere near the blade
    assert not summ["cut_complete"] and summ["stop_reason"] == "stroke" and summ["severed_at_mm"] is None
    series = pd.read_csv(run_dir / "series.csv")
    assert (series["intact_cross"] == summ["bonds_cut_plane"]).all()
    # independent check: the intact bond graph no longer joins the two clamps
    bonds = pd.read_csv(run_dir / "bonds_initial.csv")
    broken = set(map(tuple, np.sort(breaks[["id1", "id2"]].values, axis=1)))
    intact = np.array([b for b in np.sort(bonds[["id1", "id2"]].values, axis=1) if tuple(b) not in broken])
    n = len(packing.radius)
    _, comp = connected_components(coo_matrix((np.ones(len(intact)), (intact[:, 0] - 1, intact[:, 1] - 1)),
                                              shape=(n, n)), directed=False)
    left = set(comp[packing.x[:, 0] < -x_clamp])
    right = set(comp[packing.x[:, 0] > x_clamp])
    assert left and right and not left & right
