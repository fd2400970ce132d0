"""RunReport and results.csv: one row per requested job, in the order the jobs were given."""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from calib.errors import SpecError
from calib.io import atomic_write_bytes
from calib.model.job import Job
from calib.run import store

if TYPE_CHECKING:  # pandas is imported lazily: dask workers import calib.run but never build reports
    import pandas as pd

STATUSES = ("ok", "reused", "failed")
RESULT_COLUMNS = ("status", "reason", "f_max_N", "cut_complete", "wall_s", "run_dir", "key")
RESERVED_COLUMNS = frozenset({"stage", "seed", *RESULT_COLUMNS})
_RUNNER_KEYS = frozenset({"status", "reason", "wall_s", "key", "seed", "label", "returncode",
                          "log_tail", "traceback"})


@dataclass
class RunReport:
    """Outcome of run_jobs: ``rows`` (DataFrame), ``counts`` (done/reused/failed), ``summaries``."""

    rows: pd.DataFrame
    counts: dict[str, int]
    summaries: list[dict[str, Any] | None] = field(default_factory=list)

    def to_frame(self) -> pd.DataFrame:
        """A copy of the rows, safe to modify."""
        return self.rows.copy()

    @property
    def failed(self) -> pd.DataFrame:
        """Only the failed rows (stage, labels, reason, run_dir...)."""
        return self.rows[self.rows["status"] == "failed"]


def check_labels(jobs: Sequence[Job]) -> list[str]:
    """Label keys in first-seen order; SpecError if one would overwrite a fixed results column."""
    keys: dict[str, None] = {}
    for job in jobs:
        for k in job.label:
            if k in RESERVED_COLUMNS:
                raise SpecError(f"label key {k!r} ({job.stage}) clashes with a results.csv column; rename it")
            keys.setdefault(k, None)
    return list(keys)


def _cell(value: Any) -> Any:
    """Scalars stay as they are; lists/dicts become JSON text so every cell is CSV/parquet friendly."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, allow_nan=True, sort_keys=True)


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def make_report(jobs: Sequence[Job], outcomes: Sequence[tuple[str, Mapping[str, Any]]], root: Path) -> RunReport:
    """Build the report from (status, record) per job; records are summary.json / failed.json dicts."""
    import pandas as pd

    label_keys = check_labels(jobs)
    extras: dict[str, None]  # an ordered set of extra column names
    rows, summaries, extras = [], [], {}
    for job, (status, record) in zip(jobs, outcomes):
        row: dict[str, Any] = {"stage": job.stage}
        row.update({k: _cell(job.label.get(k)) for k in label_keys})
        f = record.get("f_max_N")
        row.update({
            "seed": job.seed,
            "status": status,
            "reason": record.get("reason", "") if status == "failed" else "",
            "f_max_N": f if status != "failed" and isinstance(f, (int, float)) and not isinstance(f, bool) else math.nan,
            "cut_complete": record.get("cut_complete") if status != "failed" else None,
            "wall_s": record.get("wall_s", math.nan),
            "run_dir": str(store.run_path(root, job.key)),
            "key": job.key,
        })
        if status != "failed":
            for k, v in record.items():
                if k not in _RUNNER_KEYS and k not in row and k not in label_keys and _is_scalar(v):
                    extras.setdefault(k, None)
                    row[k] = v
        rows.append(row)
        summaries.append(dict(record) if status != "failed" else None)
    columns = ["stage", *label_keys, "seed", *RESULT_COLUMNS, *sorted(extras)]
    frame = pd.DataFrame(rows, columns=columns)
    frame["f_max_N"] = frame["f_max_N"].astype(float)
    frame["wall_s"] = frame["wall_s"].astype(float)
    counts = {"done": 0, "reused": 0, "failed": 0}
    for status, _ in outcomes:
        counts["done" if status == "ok" else status] += 1
    return RunReport(rows=frame, counts=counts, summaries=summaries)


def write_results(report_or_df: RunReport | pd.DataFrame, out_dir: Path | str) -> dict[str, Path]:
    """Write results.csv (and results.parquet when pyarrow is available) atomically into ``out_dir``."""
    frame = report_or_df.rows if isinstance(report_or_df, RunReport) else report_or_df
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {"csv": out / "results.csv"}
    atomic_write_bytes(written["csv"], frame.to_csv(index=False).encode("utf-8"))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    buf = io.BytesIO()
    try:
        frame.to_parquet(buf, index=False)
    except Exception:  # mixed-type label columns: store them as text rather than not at all
        buf = io.BytesIO()
        loose = frame.copy()
        for col in loose.columns[loose.dtypes == object]:
            loose[col] = loose[col].map(lambda v: None if v is None else str(v))
        loose.to_parquet(buf, index=False)
    written["parquet"] = out / "results.parquet"
    atomic_write_bytes(written["parquet"], buf.getvalue())
    return written
