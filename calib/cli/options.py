"""The command-line options every verb shares (typer Option objects) and their one check."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ..errors import SpecError

if TYPE_CHECKING:
    from ..run.execution import Execution

JOBS = typer.Option(0, "--jobs", help="engines at once (default: [campaign].jobs or every core)")
STORE = typer.Option(None, "--store", help="run store folder (default $CALIB_STORE or ~/.cache/calib/store)")
QUIET = typer.Option(False, "--quiet", help="no progress bar: one log line per finished run")
SCHED = typer.Option(None, "--scheduler", help="tcp://HOST:PORT of an existing Dask cluster")


def check_jobs(jobs: int) -> int:
    """``--jobs`` as given: a count of engines, or 0 for the default ([campaign].jobs, else every core)."""
    if jobs < 0:
        raise SpecError(f"--jobs must be >= 1 (or 0: [campaign].jobs, else every core), got {jobs}")
    return jobs


def execution(camp, jobs: int, store: Path | None, quiet: bool, scheduler: str | None = None) -> Execution:
    """The one Execution of a verb, from its shared options: ``--jobs`` checked, 0 replaced by the campaign's
    [campaign].jobs (still 0, every core, when unset). Imported here, not for ``calib --help``."""
    from ..run.execution import Execution

    jobs = check_jobs(jobs) or (camp.settings["campaign"]["jobs"] if camp else 0)
    return Execution(jobs=jobs, store=store, scheduler=scheduler, quiet=quiet)
