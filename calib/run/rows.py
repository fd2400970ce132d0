"""The row runner: one engine run per row of a table (a campaign's model, fixed values and the row's parameters).

Every stage that runs the engine calls ``simulate_rows``; identical runs are reused from the run store. ``Simulate``
is what the calibration and the loop run their rows with; ``EngineSimulator`` is the engine's.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Protocol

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


class Simulate(Protocol):
    """Runs a table's rows (parameter columns and ``seed``) as ``stage``: the rows come back, one per row in order,
    with ``f_max_N`` (and any other response), ``status`` ("ok" or "failed") and ``reason`` (why a run failed)."""

    def __call__(self, rows: pd.DataFrame, stage: str) -> pd.DataFrame: ...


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


class EngineSimulator:
    """``Simulate`` on the engine: ``simulate_rows`` into OUT/<stage>/ with the ``fixed`` values and ``execution``.

    Keeps the runner's full record of every call per stage and rewrites OUT/<stage>/results.csv with all of them
    (``simulate_rows`` alone would leave only the last call's there)."""

    def __init__(self, camp: Campaign, out: Path, execution: Execution, fixed: Mapping[str, Any] | None = None):
        self.camp, self.out, self.execution, self.fixed = camp, Path(out), execution, dict(fixed or {})
        self.records: dict[str, list[pd.DataFrame]] = {}

    def __call__(self, rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        table = simulate_rows(self.camp, rows, stage, self.out, self.fixed, self.execution)
        d = self.out / stage
        try:
            self.records.setdefault(stage, []).append(pd.read_csv(d / "results.csv"))
            write_results(pd.concat(self.records[stage], ignore_index=True), d)
        except Exception:  # the full record is a convenience; the caller only needs `table`
            pass
        return table
