"""Campaign progress on stderr: a rich bar (done/reused/failed, ETA), or one line per run when quiet.

The bar counts only runs that need the engine, so reused runs do not distort the ETA.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any, Mapping, TextIO, cast

from calib.model.job import Job
from calib.run import store

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID


def describe(job: Job) -> str:
    """Short human name of a run: stage, label values and seed."""
    label = " ".join(f"{k}={v}" for k, v in job.label.items())
    return " ".join(part for part in (job.stage, label, f"seed={job.seed}") if part)


class CampaignProgress:
    """Context manager fed one ``finished()`` call per engine run the campaign completes."""

    def __init__(self, to_run: int, reused: int, failed_kept: int = 0, quiet: bool = False,
                 stream: TextIO | None = None):
        self.to_run, self.quiet = to_run, quiet
        self.stream = stream
        self.counts = {"done": 0, "reused": reused, "failed": failed_kept}
        self.finished_n = 0
        self._progress: Progress | None = None
        self._task: TaskID | None = None

    def _out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _counts_text(self) -> str:
        c = self.counts
        return f"done {c['done']} · reused {c['reused']} · failed {c['failed']}"

    def __enter__(self) -> "CampaignProgress":
        if self.quiet or not self.to_run:  # nothing to watch: one line instead of an empty bar
            if self.counts["reused"] or self.counts["failed"]:
                self._line(f"calib run: {self.to_run} to run, {self.counts['reused']} reused"
                           + (f", {self.counts['failed']} kept failed" if self.counts["failed"] else ""))
            return self
        from rich.console import Console
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)

        console = Console(file=self.stream, stderr=self.stream is None)
        self._progress = Progress(
            SpinnerColumn(), TextColumn("[bold]runs"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[counts]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            console=console, transient=False,
        )
        self._progress.start()
        self._task = self._progress.add_task("runs", total=self.to_run, counts=self._counts_text())
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._progress is not None:
            self._progress.stop()

    def _line(self, text: str) -> None:
        out = self._out()
        out.write(text + "\n")
        out.flush()

    def finished(self, job: Job, record: Mapping[str, Any]) -> None:
        """Count one completed engine run and show it."""
        ok = record.get("status") == "ok"
        self.counts["done" if ok else "failed"] += 1
        self.finished_n += 1
        wall = record.get("wall_s")
        wall_txt = f"{wall:.1f} s" if isinstance(wall, (int, float)) else "-"
        folder = f"{store.RUNS}/{job.key[:store.KEY_CHARS]}"
        if self.quiet:
            tail = "" if ok else f" - {record.get('reason', '')}"
            self._line(f"calib run [{self.finished_n}/{self.to_run}] {'ok' if ok else 'FAILED'} "
                       f"{describe(job)} {wall_txt} {folder}{tail}")
            return
        if self._progress is not None:
            if not ok:
                from rich.markup import escape

                self._progress.console.print(
                    f"[red]failed[/red] {escape(describe(job))}: {escape(str(record.get('reason', '')))} "
                    f"[dim]({folder}/log.txt)[/dim]")
            self._progress.update(cast("TaskID", self._task), advance=1, counts=self._counts_text())  # set with bar
