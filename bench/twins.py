"""Lab-like specimen data made with the engine, for the loop's twins (tests/test_loop_twins.py) and its cost bench
(bench/bench_loop.py).

A lab-like twin is made the way a lab makes data: each specimen is its own straw (its own packing seed, never one of
the seeds calib simulates with), its caliper diameter jitters around the nominal 6 mm (sd CALIPER_SD_MM, read to
0.01 mm), and its whole curve, from first contact as a testing machine records it, carries a lognormal
CURVE_SCATTER instrument scatter on top of the packing-to-packing scatter.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from calib.loop.measured import write_specimens
from calib.model import seeds
from calib.model.simulate import force_table
from calib.run.execution import Execution
from calib.stages.workflow import simulate_rows

CURVE_SCATTER = 0.03
CALIPER_SD_MM = 0.02
N_SPECIMENS = 6

# (covariate column, its values, the spec values of each condition's truth, specimen seed base)
Twin = tuple[str, tuple[float, ...], Callable[[float], dict[str, Any]], int]


def contact_curve(run_dir: Path) -> pd.DataFrame:
    """A run's force-displacement curve from first contact, as a testing machine records it."""
    ft = force_table(run_dir, json.loads((run_dir / "params.json").read_text()))
    return ft[ft["displacement_mm"] >= 0][["displacement_mm", "force_N"]].reset_index(drop=True)


def lab_twin(camp: Any, name: str, folder: Path, store: Path, twin: Twin,
             n_specimens: int = N_SPECIMENS) -> tuple[Path, int]:
    """The specimen folder of `twin` (made with the engine on `camp`'s model, runs in `store`) and the number of
    truth runs it took; a failed truth run raises, since a twin without it would drop a specimen."""
    col, values, truth, base = twin
    g = seeds.rng(base, f"twin-{name}")
    rows, meta = [], []
    for ci, x in enumerate(values):
        for j in range(n_specimens):
            d = round(6.0 + CALIPER_SD_MM * float(g.standard_normal()), 2)
            rows.append({"seed": base + n_specimens * ci + j + 1, "diameter_mm": d, **truth(x)})
            meta.append({"specimen": f"{name}-{ci + 1}-{j + 1}", "diameter_mm": d, "moisture_pct": 17.2,
                         "blade_speed_mm_min": 60.0, "variety": "tiny", col: x,
                         "scale": float(np.exp(CURVE_SCATTER * g.standard_normal()))})
    runs = simulate_rows(camp, pd.DataFrame(rows), f"truth-{name}", folder / "truth", {},
                         Execution(jobs=2, store=store, quiet=True))
    if (runs["status"] == "failed").any():
        raise RuntimeError(f"twin {name}: truth runs failed: {runs.loc[runs['status'] == 'failed', 'reason'].tolist()}")
    curves = {}
    for m, (_, r) in zip(meta, runs.iterrows()):
        ft = contact_curve(Path(r["run_dir"]))
        curves[m["specimen"]] = ft.assign(force_N=ft["force_N"] * m["scale"])
    table = pd.DataFrame(meta).drop(columns="scale")
    return write_specimens(folder / "measured", table, curves), len(rows)
