"""Data shipped with calib: the reference paper's tables (Zheng et al. 2021), usable from any folder.

    from calib.data import paper_table
    paper_table("table5_ccd.csv")            # Path to the installed copy

On the command line ``python -m calib.data table5_ccd.csv`` prints that path (``python -m calib.data`` lists the
tables), e.g. ``calib ccd --results "$(python -m calib.data table5_ccd.csv)" --optimize --target 199 --out OUT``.

The tables (calib/data/paper/):
- ``table1_parameters.csv``: Table 1 (parameters, ranges, fixed values) with Table 7's final values. The paper's
  Table 1 swaps the labels "normal"/"shear" of ball-ball-kn/ks and ball-facet-kn/ks and of the damping rows; the
  symbols (kn = normal) are the reliable part. Its N/m for pb_kn/pb_ks is PFC's stress per length (N/m^3).
- ``table3_steepest.csv``: the steepest-ascent steps as printed (the relative-error column as printed).
- ``table5_ccd.csv``: the central composite design runs as printed, coded and actual levels (Table 4 coding).
- ``table8_verification.csv``: measured vs simulated peak cutting force at 13/15/17 mm (the measured values are
  means; the 15 mm value is the mean of 30 specimens).

calib/data/blocks/ holds the first block of every shipped straw, from which carved packings are cut (calib.model.block,
docs/packing.md).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError

PAPER_DIR = Path(__file__).resolve().parent / "paper"


def paper_tables() -> list[str]:
    """File names of the shipped paper tables."""
    return sorted(p.name for p in PAPER_DIR.glob("*.csv"))


def paper_table(name: str) -> Path:
    """Path of one shipped paper table (``"table5_ccd.csv"``; the ``.csv`` may be left out)."""
    fname = name if name.endswith(".csv") else f"{name}.csv"
    path = PAPER_DIR / fname
    if not path.is_file():
        raise InputError(f"no paper table {name!r}; the shipped tables are {', '.join(paper_tables())}")
    return path

