"""The default ``simulate`` (the engine) and the reading of any ``simulate``'s answer."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from ..run.execution import Execution
from .base import RESPONSE, STAGE, CalibrationInputError, Simulate


class EngineSimulator:
    """The default ``simulate``: one engine run per row via ``calib.run.rows.simulate_rows`` (stage "calibrate").

    Keeps the runner's full record of every run and rewrites OUT/calibrate/results.csv with all of them after each
    batch (``simulate_rows`` alone would leave only the last batch there).
    """

    def __init__(self, camp, out: Path, execution: Execution, fixed: Mapping[str, Any] | None = None):
        self.camp, self.out, self.execution, self.fixed = camp, Path(out), execution, dict(fixed or {})
        self.records: list[pd.DataFrame] = []

    def __call__(self, rows: pd.DataFrame) -> pd.DataFrame:
        from ..run import write_results
        from ..run.rows import simulate_rows

        table = simulate_rows(self.camp, rows, STAGE, self.out, self.fixed, self.execution)
        d = self.out / STAGE
        try:
            self.records.append(pd.read_csv(d / "results.csv"))
            write_results(pd.concat(self.records, ignore_index=True), d)
        except Exception:  # the full record is a convenience; the calibration itself only needs `table`
            pass
        return table


def call_simulate(simulate: Simulate, rows: pd.DataFrame) -> tuple[np.ndarray, list[str], list[str]]:
    """F_max, status and reason per row from a simulate callable's answer (array or DataFrame)."""
    res = simulate(rows.copy())
    if isinstance(res, pd.DataFrame):
        if RESPONSE not in res.columns:
            raise CalibrationInputError(f"calibrate: simulate returned a table without {RESPONSE!r}")
        f = res[RESPONSE].to_numpy(dtype=float)
        status = (res["status"].astype(str).tolist() if "status" in res.columns
                  else ["ok" if np.isfinite(v) else "failed" for v in f])
        reason = (res["reason"].fillna("").astype(str).tolist() if "reason" in res.columns else [""] * len(f))
    else:
        f = np.asarray(res, dtype=float).ravel()
        status = ["ok" if np.isfinite(v) else "failed" for v in f]
        reason = [""] * len(f)
    if len(f) != len(rows):
        raise CalibrationInputError(f"calibrate: simulate returned {len(f)} values for {len(rows)} rows")
    status = ["failed" if not np.isfinite(v) else s for v, s in zip(f, status)]
    return f, status, reason
