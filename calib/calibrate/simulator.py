"""The reading of a ``Simulate``'s answer (calib.run.rows: the one simulator type, the engine's included)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..run.rows import Simulate
from .base import RESPONSE, STAGE, CalibrationInputError


def call_simulate(simulate: Simulate, rows: pd.DataFrame) -> tuple[np.ndarray, list[str], list[str]]:
    """F_max, status and reason per row from a simulate's answer (a table; a missing status is "failed" where F_max
    is not finite, a missing reason empty)."""
    res = simulate(rows.copy(), STAGE)
    if not isinstance(res, pd.DataFrame) or RESPONSE not in res.columns:
        raise CalibrationInputError(f"calibrate: simulate must return a table (DataFrame) with {RESPONSE!r}, got "
                                    f"{type(res).__name__}")
    f = res[RESPONSE].to_numpy(dtype=float)
    if len(f) != len(rows):
        raise CalibrationInputError(f"calibrate: simulate returned {len(f)} values for {len(rows)} rows")
    status = res["status"].astype(str).tolist() if "status" in res.columns else ["ok"] * len(f)
    reason = res["reason"].fillna("").astype(str).tolist() if "reason" in res.columns else [""] * len(f)
    status = ["failed" if not np.isfinite(v) else s for v, s in zip(f, status)]
    return f, status, reason
