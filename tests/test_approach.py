"""[blade].approach = "contact": the blade starts clearance_mm of travel before it first touches a particle, exactly
(calib.model.geometry.first_contact_travel), and its stroke is as much shorter; on the engine the first blade force
comes after that travel."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib.model import geometry, simulate
from calib.stages.run import load_with_overrides
from tests.test_timestep import TINY


def _job(values):
    s = load_with_overrides(TINY, None).with_values(values)
    return s, simulate.build_job(s)


def _blade_triangles_mm(job) -> np.ndarray:
    """The ASCII STL's facets (its vertex lines, three per facet), mm."""
    v = [[float(c) for c in m.groups()] for m in re.finditer(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", job.files["blade.stl"])]
    return np.array(v).reshape(-1, 3, 3) * 1e3


def _particles_mm(job) -> tuple[np.ndarray, np.ndarray]:
    rows = [ln.split() for ln in job.files["straw.data"].split("Atoms")[1].strip().splitlines() if ln.strip()]
    a = np.array([[float(v) for v in r[:7]] for r in rows])  # id type diameter density x y z
    keep = a[:, 1] == 1
    return a[keep, 4:7] * 1e3, a[keep, 2] / 2 * 1e3


@pytest.mark.parametrize("d", [5.0, 8.0])
def test_the_blade_starts_its_clearance_before_the_first_particle(d):
    s, top = _job({"diameter_mm": d, "seed": 3})
    _, contact = _job({"diameter_mm": d, "seed": 3, "approach": "contact"})
    x, r = _particles_mm(contact)
    travel_top = geometry.first_contact_travel(_blade_triangles_mm(top), x, r)
    travel = geometry.first_contact_travel(_blade_triangles_mm(contact), x, r)
    clearance = s.params["clearance_mm"]
    assert travel == pytest.approx(clearance, abs=1e-6) and travel_top > clearance
    meta = {k: json.loads(j.files["params.json"]) for k, j in (("top", top), ("contact", contact))}
    assert meta["top"]["blade"]["approach_mm"] == 0.0
    assert meta["contact"]["blade"]["approach_mm"] == pytest.approx(travel_top - clearance, abs=1e-6)
    # the stroke is shorter by the same travel: nsteps falls by approach / (v dt)
    dt = meta["top"]["timestep"]["dt_s"]
    saved = meta["contact"]["blade"]["approach_mm"] * 1e-3 / (s.params["speed_m_s"] * dt)
    assert meta["top"]["nsteps"] - meta["contact"]["nsteps"] == pytest.approx(saved, abs=1.5)


def test_approach_takes_top_or_contact_only():
    from calib.errors import SpecError
    from calib.model import spec

    assert spec.defaults()["approach"] == "top"
    with pytest.raises(SpecError, match=r"\[blade\]\.approach must be 'top' or 'contact'"):
        spec.from_mapping({"blade": {"approach": "near"}})


@pytest.mark.engine
def test_on_the_engine_the_first_blade_force_comes_after_the_clearance(tmp_path):
    """The 5 mm tiny straw, packing 3 (0.91 mm of air above the nominal top under the edge): with approach =
    "contact" the first non-zero blade force is sampled within one sample interval after clearance / (v dt)
    steps (less the 1-2 um the packing's particles move before it); with "top" 0.91 mm later."""
    from calib.run import run_jobs

    first, contact_mm = {}, {}
    for mode in ("top", "contact"):
        s, job = _job({"diameter_mm": 5.0, "seed": 3, "approach": mode, "samples": 2000})
        rep = run_jobs([job], tmp_path / "store", n_jobs=1, quiet=True)
        ser = pd.read_csv(f"{rep.rows['run_dir'].iloc[0]}/series.csv")
        touched = ser.index[(ser[["fx", "fy", "fz"]] != 0).any(axis=1)]
        meta = json.loads(job.files["params.json"])
        every = meta["every"]
        first[mode] = (float(ser["step"].iloc[touched[0]]), every, meta)
        ft = simulate.force_table(Path(rep.rows["run_dir"].iloc[0]), meta)
        contact_mm[mode] = float(ft["displacement_mm"].iloc[touched[0]])
    dt = first["contact"][2]["timestep"]["dt_s"]
    expect = s.params["clearance_mm"] * 1e-3 / (s.params["speed_m_s"] * dt)
    step, every, _ = first["contact"]
    micron = 1e-6 / (s.params["speed_m_s"] * dt)  # the packing relaxes by about 1 um before contact
    assert expect - 2 * micron <= step <= expect + 1.5 * every
    approach = first["contact"][2]["blade"]["approach_mm"]
    assert approach > 0.5
    later = first["top"][0] - step
    assert later == pytest.approx(approach * 1e-3 / (s.params["speed_m_s"] * dt), abs=2 * every)
    # force.csv's displacement is from the straw top either way: first contact at the same displacement
    sample_mm = every * s.params["speed_m_s"] * dt * 1e3
    assert contact_mm["contact"] == pytest.approx(contact_mm["top"], abs=2 * sample_mm)
    assert contact_mm["top"] == pytest.approx(approach, abs=2 * sample_mm)
