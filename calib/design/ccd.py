"""Rotatable central composite design (CCD).

``2^k`` factorial points at ±1, ``2k`` axial points at ±α on each axis and ``n_center`` centre points, with
``α = (2^k)^(1/4)`` so the prediction variance depends only on the distance from the centre (rotatable):
α = 1.41421 for k=2, 1.68179 for k=3.  Standard order: factorial points in Yates order (first factor changes
fastest), then axial points (-α, +α for each factor in turn), then the centre points.

Regions a fitted surface is searched in (coded units): the factorial cube ``|x_j| <= 1``, the rotatable sphere
``||x|| <= α`` (where a rotatable design supports its predictions) and the axial box ``|x_j| <= α``.
"""

from __future__ import annotations

import itertools
import string
from typing import Sequence

import numpy as np
import pandas as pd

from calib.design.factors import Factor, to_actual
from calib.errors import SpecError

REGIONS = {"cube": "factorial cube (|coded| <= 1)", "sphere": "rotatable sphere (radius α)",
           "axial": "axial box (|coded| <= α)"}


def design_alpha(coded) -> float:
    """Axial distance of a design: the largest |coded| value of any run (1 for a factorial or face-centred CCD)."""
    a = float(np.max(np.abs(np.asarray(coded, dtype=float)))) if np.size(coded) else 0.0
    return a if a > 0 else 1.0


def design_region(coded) -> str:
    """The design's own region: ``"sphere"`` for a circumscribed CCD (α > 1), else ``"cube"``."""
    return "sphere" if design_alpha(coded) > 1 + 1e-6 else "cube"


def rotatable_alpha(k: int) -> float:
    """α = (2^k)^(1/4), the axial distance that makes a full-factorial CCD rotatable."""
    return float((2.0 ** k) ** 0.25)


def rotatable_ccd(k: int, n_center: int = 5, names: Sequence[str] | None = None,
                  alpha: float | None = None) -> pd.DataFrame:
    """Coded CCD in standard order: columns ``std_order, point_type, <names...>``.

    ``names`` default to ``A, B, C...``; ``alpha`` defaults to the rotatable value (override e.g. 1.0 for a
    face-centred design).  Runs: ``2^k + 2k + n_center`` (13 for k=2 with 5 centre points).
    """
    if int(k) != k or k < 2:
        raise SpecError(f"CCD: need k >= 2 factors, got k={k}")
    k = int(k)
    if int(n_center) != n_center or n_center < 0:
        raise SpecError(f"CCD: n_center must be a whole number >= 0, got {n_center}")
    names = list(names) if names is not None else list(string.ascii_uppercase[:k])
    if len(names) != k or len(set(names)) != k:
        raise SpecError(f"CCD: need {k} distinct factor names, got {names}")
    a = rotatable_alpha(k) if alpha is None else float(alpha)
    if not a > 0:
        raise SpecError(f"CCD: alpha must be > 0, got {alpha}")
    rows, types = [], []
    # Yates order: first factor fastest -> reverse the itertools.product tuple
    for combo in itertools.product((-1.0, 1.0), repeat=k):
        rows.append(list(reversed(combo)))
        types.append("factorial")
    for j in range(k):
        for s in (-a, a):
            pt = [0.0] * k
            pt[j] = s
            rows.append(pt)
            types.append("axial")
    for _ in range(int(n_center)):
        rows.append([0.0] * k)
        types.append("center")
    df = pd.DataFrame(rows, columns=names)
    df.insert(0, "point_type", types)
    df.insert(0, "std_order", np.arange(1, len(df) + 1))
    return df


def ccd_design(factors: Sequence[Factor], n_center: int = 5, alpha: float | None = None) -> pd.DataFrame:
    """CCD run table for ``factors``: ``std_order, point_type, <name>_coded..., <name>...`` (actual values)."""
    factors = list(factors)
    names = [f.name for f in factors]
    coded = rotatable_ccd(len(factors), n_center=n_center, names=names, alpha=alpha)
    actual = to_actual(coded, factors)
    out = coded[["std_order", "point_type"]].copy()
    for n in names:
        out[f"{n}_coded"] = coded[n]
    for n in names:
        out[n] = actual[n]
    return out
