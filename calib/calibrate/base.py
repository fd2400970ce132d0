"""Names every part of the calibration shares: the response column, stop reasons, the input error, point keys."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..design.factors import Factor
from ..errors import CalibError

RESPONSE = "f_max_N"
STAGE = "calibrate"
STOP_MET = "target met"
STOP_BUDGET = "budget spent"


class CalibrationInputError(CalibError):
    """Bad input to ``calibrate``: unknown factor, tol <= 0, budget < n_init, ... (one line, names the fix)."""


def coded_row(row: Mapping[str, Any], factors: Sequence[Factor]) -> np.ndarray:
    """The coded point of a run record (its ``NAME_coded`` columns)."""
    return np.array([float(row[f"{f.name}_coded"]) for f in factors])


def point_key(x: np.ndarray) -> tuple:
    """A hashable key for a coded point: points equal to 9 decimals are the same point."""
    return tuple(np.round(np.asarray(x, float), 9))


def fmt(actual: Mapping[str, float]) -> str:
    """``name=value`` pairs to 4 significant digits, for progress lines."""
    return ", ".join(f"{k}={v:.4g}" for k, v in actual.items())
