"""The row runner: one engine run per row of a table (a campaign's model, fixed values and the row's parameters).

Every stage that runs the engine calls ``simulate_rows``; identical runs are reused from the run store.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np
import pandas as pd

from calib.model import simulate
from calib.model.pack import make_packings
from calib.run import engines_at_once, run_jobs, write_results
from calib.run.execution import Execution

if TYPE_CHECKING:
    from calib.model.campaign import Campaign

RESPONSE = "f_max_N"
GEOMETRY_KEYS = ("diameter_mm", "length_mm", "particle_diameter_mm", "size_spread", "seed", "pack_method", "gap")


def simulate_rows(camp: Campaign, rows: pd.DataFrame, stage: str, out: Path, fixed: Mapping[str, Any],
                  execution: Execution) -> pd.DataFrame:
    """Run one simulation per row (model + fixed + the row's parameter columns + seed); results joined to rows.

    ``execution.jobs`` engines (and packings) at once; 0 means every core. The runner's record goes to
    OUT/<stage>/results.csv; failed runs are listed in ``attrs["warnings"]``."""
    params = [c for c in rows.columns if c in camp.model.params and c != "seed"]
    specs = []
    for _, r in rows.iterrows():
        values = {**fixed, **{c: (float(r[c]) if isinstance(r[c], (int, float, np.floating)) else r[c])
                              for c in params}}
        values["seed"] = int(r["seed"])
        specs.append(camp.model.with_values(values, where=f"{stage}: "))
    geos = {tuple(s.params[k] for k in GEOMETRY_KEYS): s.params for s in specs}
    packings = dict(zip(geos, make_packings(list(geos.values()), engines_at_once(execution.jobs),
                                             execution.cache)))
    jobs = [simulate.build_job(s, stage=stage, label={c: r[c] for c in rows.columns if c != "seed"},
                               packing=packings[tuple(s.params[k] for k in GEOMETRY_KEYS)])
            for s, (_, r) in zip(specs, rows.iterrows())]
    report = run_jobs(jobs, execution.root, n_jobs=execution.jobs, quiet=execution.quiet,
                      scheduler=execution.scheduler)
    (out / stage).mkdir(parents=True, exist_ok=True)
    write_results(report, out / stage)
    res = report.rows
    table = rows.reset_index(drop=True).copy()
    for col in ("status", "reason", RESPONSE, "cut_complete", "wall_s", "run_dir"):
        table[col] = res[col].values
    failed = table[table["status"] == "failed"]
    if len(failed):
        table.attrs["warnings"] = [f"{len(failed)} run(s) failed: {failed['reason'].iloc[0]}"]
    return table
