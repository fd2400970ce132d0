"""The campaign runner: run many engine jobs in parallel, content-addressed, resumable after kill -9.

    report = run_jobs(jobs, root)            # local pool, n_jobs engines at once
    report = run_jobs(jobs, root, scheduler="tcp://head:8786")   # an existing dask cluster
    write_results(report, out_dir)           # results.csv (+ results.parquet)

Every job is stored in ``root/runs/<key[:20]>/`` (see calib.run.store). A run that finished ok is never
computed again, whichever stage or campaign asks for it; failed runs are retried unless
``retry_failed=False``. Calling run_jobs again after a crash or kill simply continues.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from calib.errors import SpecError
from calib.model import engine
from calib.model.job import Job, job_key, load_parser
from calib.run import store
from calib.run.results import RunReport, check_labels, make_report, write_results

__all__ = ["Job", "RunReport", "engines_at_once", "run_jobs", "with_engine", "write_results", "job_key"]


def with_engine(jobs: Sequence[Job]) -> list[Job]:
    """The jobs, those rendered for calib's engine build (`Job.needs_engine`) given its path and id: the build is
    found (and compiled on first use) here, when the jobs are about to run, never when their decks are rendered."""
    jobs = list(jobs)
    if not any(j.needs_engine for j in jobs):
        return jobs
    exe = engine.calib_lmp()
    build = engine.engine_id(exe)
    return [j.with_engine(str(exe), build) if j.needs_engine else j for j in jobs]


def plan(jobs: Sequence[Job], root: Path, retry_failed: bool) -> tuple[list[Job], dict[str, dict[str, Any]]]:
    """Split jobs into distinct ones that need the engine and stored records that can be reused."""
    todo: list[Job] = []
    stored: dict[str, dict[str, Any]] = {}
    seen: set[str] = set()
    for job in jobs:
        if job.key in seen:
            continue
        seen.add(job.key)
        record = store.read_record(store.run_path(root, job.key), job.key)
        if record is not None and (record["status"] == "ok" or not retry_failed):
            stored[job.key] = record
        else:
            todo.append(job)
    return todo, stored


def outcomes(jobs: Sequence[Job], fresh: dict[str, dict], stored: dict[str, dict]) -> list[tuple[str, dict]]:
    """(status, record) per input job: the first row of a freshly run key is ok, its duplicates reused."""
    out, seen = [], set()
    for job in jobs:
        if job.key in fresh:
            record = fresh[job.key]
            status = "failed" if record["status"] != "ok" else ("reused" if job.key in seen else "ok")
            seen.add(job.key)
        else:
            record = stored[job.key]
            status = "reused" if record["status"] == "ok" else "failed"
        out.append((status, record))
    return out


def engines_at_once(n_jobs: int | None) -> int:
    """The number of engines to run at once: ``n_jobs``, or one per core where it is 0 or None (every verb's
    default)."""
    return int(n_jobs or os.cpu_count() or 1)


def run_jobs(
    jobs: Sequence[Job],
    root: Path,
    n_jobs: int | None = os.cpu_count(),
    scheduler: str | None = None,
    quiet: bool = False,
    retry_failed: bool = True,
    shared_storage: bool = True,
) -> RunReport:
    """Run every job not already stored under ``root`` and return one report row per job, in order.

    ``n_jobs`` engines run at once locally; with ``scheduler`` ("tcp://host:port") the jobs go to that
    dask cluster instead (``n_jobs`` is then ignored: worker threads set the concurrency) and ``root``
    must be on storage shared by the workers at the same path, unless ``shared_storage=False`` (the
    workers ship run folders back to this process). Engine or parser failures become failed rows;
    Ctrl-C kills the running engines and re-raises KeyboardInterrupt, keeping finished runs.
    """
    from calib.run import local
    from calib.run.progress import CampaignProgress

    jobs = list(jobs)
    bad = [type(j).__name__ for j in jobs if not isinstance(j, Job)]
    if bad:
        raise SpecError(f"run_jobs needs calib.run.Job objects, got {bad[0]}")
    jobs = with_engine(jobs)
    n_jobs = engines_at_once(n_jobs)
    if n_jobs < 1:
        raise SpecError(f"n_jobs must be at least 1, got {n_jobs}")
    check_labels(jobs)
    for parser in sorted({j.parser for j in jobs}):
        load_parser(parser)
    root = Path(root).expanduser().resolve()
    store.runs_dir(root).mkdir(parents=True, exist_ok=True)
    store.clean_stale(root)

    todo, stored = plan(jobs, root, retry_failed)
    if scheduler is None:
        local.check_engines(todo)
    fresh: dict[str, dict[str, Any]] = {}
    reused = sum(1 for r in stored.values() if r["status"] == "ok")
    with CampaignProgress(len(todo), reused, len(stored) - reused, quiet=quiet) as progress:

        def on_done(job: Job, record: dict[str, Any]) -> None:
            fresh[job.key] = record
            progress.finished(job, record)

        if scheduler is None:
            local.run_pool(todo, root, n_jobs, on_done)
        else:
            from calib.run import distributed

            distributed.run_cluster(todo, root, scheduler, on_done, shared_storage=shared_storage)
    return make_report(jobs, outcomes(jobs, fresh, stored), root)
