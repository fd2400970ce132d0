"""Run engines on this machine: one run in a folder, and a thread pool keeping ``n_jobs`` engines busy.

Threads are enough: each only waits on its engine subprocess, which does the heavy work. Every engine
starts in its own session (process group) so a timeout or Ctrl-C kills it and everything it spawned
(mpirun ranks...), and nothing else; and it is SIGKILLed if calib dies, even by SIGKILL (calib.model.engine.start).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

from calib.errors import CalibError, EngineError
from calib.model.engine import private_mpi_session, start
from calib.model.job import Job, load_parser
from calib.run import store

GRACE_S = 2.0
"""Seconds between SIGTERM and SIGKILL when stopping an engine (lets mpirun tidy up)."""

_REASON_CHARS = 400


class Cancelled(Exception):
    """The campaign was interrupted; the run is abandoned, not failed."""


class ProcessGroup:
    """An engine started with start_new_session=True: it and its children can be signalled together.

    The leader is only reaped after the final group-wide SIGKILL, so its pid (= the group id) cannot
    be reused by a stranger while we may still signal it.
    """

    def __init__(self, popen: subprocess.Popen, grace_s: float = GRACE_S):
        self.popen = popen
        self.grace_s = grace_s
        self.stopped_by: str | None = None  # "timeout" or "cancel", first one wins
        self._lock = threading.Lock()
        self._reaped = False

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the whole group unless it is already reaped."""
        with self._lock:
            if self._reaped:
                return
            try:
                os.killpg(self.popen.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def stop(self, why: str) -> None:
        """SIGTERM the group now and SIGKILL it after the grace period."""
        with self._lock:
            if self.stopped_by is None:
                self.stopped_by = why
        self.signal(signal.SIGTERM)
        timer = threading.Timer(self.grace_s, self.signal, args=(signal.SIGKILL,))
        timer.daemon = True
        timer.start()

    def wait(self) -> int:
        """Block until the leader exits, kill any leftovers of the group, reap, return the exit code."""
        if hasattr(os, "waitid"):
            try:
                os.waitid(os.P_PID, self.popen.pid, os.WEXITED | os.WNOWAIT)
            except ChildProcessError:
                pass
            self.signal(signal.SIGKILL)
            with self._lock:
                self._reaped = True
                return self.popen.wait()
        code = self.popen.wait()  # no waitid: reaping first is the best we can do
        with self._lock:
            self._reaped = True
        return code


class Canceller:
    """A campaign-wide stop switch: once pulled, no engine starts and running ones are stopped."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._groups: set[ProcessGroup] = set()
        self.cancelled = False

    def start(self, spawn: Callable[[], subprocess.Popen], grace_s: float) -> ProcessGroup:
        """Spawn under the lock, so cancel() never misses an engine that is just starting."""
        with self._lock:
            if self.cancelled:
                raise Cancelled()
            group = ProcessGroup(spawn(), grace_s)
            self._groups.add(group)
            return group

    def forget(self, group: ProcessGroup) -> None:
        with self._lock:
            self._groups.discard(group)

    def cancel(self) -> None:
        """Stop every running engine and refuse new ones."""
        with self._lock:
            self.cancelled = True
            groups = list(self._groups)
        for group in groups:
            group.stop("cancel")


@dataclass(frozen=True)
class EngineResult:
    """What happened to one engine process, as seen from outside it."""

    returncode: int | None
    wall_s: float
    timed_out: bool = False
    start_error: str | None = None


def run_engine(
    argv: Sequence[str],
    cwd: Path,
    log_path: Path,
    timeout_s: float,
    canceller: Canceller | None = None,
    on_start: Callable[[int], None] | None = None,
    grace_s: float = GRACE_S,
) -> EngineResult:
    """Run one engine with stdout+stderr into ``log_path``; raise Cancelled if the campaign stopped it."""
    canceller = canceller or Canceller()
    with open(log_path, "wb") as log, private_mpi_session() as env:

        def spawn() -> subprocess.Popen:
            return start(
                argv, cwd=cwd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True, env=env,
            )

        t0 = time.monotonic()
        try:
            group = canceller.start(spawn, grace_s)
        except OSError as exc:
            return EngineResult(None, 0.0, start_error=f"cannot start engine {argv[0]}: {exc.strerror or exc}")
        timer = threading.Timer(timeout_s, group.stop, args=("timeout",))
        timer.daemon = True
        timer.start()
        try:
            if on_start is not None:
                on_start(group.popen.pid)
            code = group.wait()
        except BaseException:  # never leave an engine running behind an error
            group.stop("cancel")
            group.wait()
            raise
        finally:
            timer.cancel()
            canceller.forget(group)
        wall = time.monotonic() - t0
    if group.stopped_by == "cancel":
        raise Cancelled()
    return EngineResult(code, wall, timed_out=group.stopped_by == "timeout")


def scan_log(log_path: Path) -> tuple[str | None, str | None]:
    """First line starting with ERROR, and last non-empty line, of an engine log."""
    first_error = last = None
    try:
        with open(log_path, "rb") as fh:
            for raw in fh:
                line = raw.decode("utf-8", "replace").strip()
                if not line:
                    continue
                last = line
                if first_error is None and line.startswith("ERROR"):
                    first_error = line
    except OSError:
        pass
    return first_error, last


def log_tail(log_path: Path, n: int = 20) -> list[str]:
    """Last ``n`` lines of a log, for failed.json (reads at most the last 64 kB)."""
    try:
        with open(log_path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 65536))
            text = fh.read().decode("utf-8", "replace")
    except OSError:
        return []
    return text.splitlines()[-n:]


def _clip(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= _REASON_CHARS else text[: _REASON_CHARS - 3] + "..."


def engine_failure(result: EngineResult, log_path: Path, timeout_s: float) -> str | None:
    """Why an engine run cannot be trusted (from exit status and log), or None if it looks fine."""
    if result.start_error:
        return _clip(result.start_error)
    if result.timed_out:
        return f"timeout after {timeout_s:g} s"
    error_line, last_line = scan_log(log_path)
    code = result.returncode
    if code:
        what = f"exit code {code}"
        if code < 0:
            try:
                what += f" ({signal.Signals(-code).name})"
            except ValueError:
                pass
        return _clip(f"{what}: {error_line or last_line or '(empty log)'}")
    if error_line:
        return _clip(error_line)
    return None


def _to_builtin(value: Any) -> Any:
    """json default: numpy scalars/arrays and other array-likes become plain Python values."""
    for attr in ("item", "tolist"):
        if hasattr(value, attr):
            try:
                return getattr(value, attr)()
            except (TypeError, ValueError):
                continue
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def check_output(output: Any, parser: str) -> tuple[dict[str, Any] | None, str | None]:
    """Validate a parser's output: a JSON-able dict whose f_max_N, if present, is a finite number."""
    if not isinstance(output, Mapping):
        return None, f"parser {parser} returned {type(output).__name__}, not a dict"
    try:
        clean = json.loads(json.dumps(dict(output), default=_to_builtin, allow_nan=True))
    except (TypeError, ValueError) as exc:
        return None, _clip(f"parser {parser} returned a value that is not JSON-serialisable: {exc}")
    if "f_max_N" in clean:
        f = clean["f_max_N"]
        if isinstance(f, bool) or not isinstance(f, (int, float)):
            return None, _clip(f"f_max_N is not a number: {f!r}")
        if not math.isfinite(f):
            return None, f"f_max_N is not finite ({f})"
    return clean, None


def write_inputs(job: Job, folder: Path) -> None:
    """Write the job's files into its run folder, byte for byte (no newline translation)."""
    for name, text in job.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8", newline="")


def execute(
    job: Job,
    folder: Path,
    canceller: Canceller | None = None,
    on_start: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run ``job`` in ``folder`` (already created) and return its record (status ok or failed).

    Only Cancelled and I/O errors of the folder itself escape; every engine or parser problem
    becomes a failed record with a one-line reason.
    """
    folder = Path(folder)
    write_inputs(job, folder)
    log_path = folder / store.LOG
    result = run_engine(job.argv, folder, log_path, float(job.timeout_s), canceller, on_start)
    base = {"status": "ok", "wall_s": round(result.wall_s, 4), "key": job.key, "seed": job.seed,
            "label": dict(job.label)}
    reason = engine_failure(result, log_path, float(job.timeout_s))
    extra: dict[str, Any] = {}
    clean = None
    if reason is None:
        try:
            output = load_parser(job.parser)(folder)
        except EngineError as exc:
            reason = _clip(str(exc) or f"parser {job.parser} rejected the output")
        except Exception as exc:  # a parser bug must not sink the whole campaign
            reason = _clip(f"parser {job.parser} crashed: {type(exc).__name__}: {exc}")
            extra["traceback"] = traceback.format_exc()
        else:
            clean, reason = check_output(output, job.parser)
    if reason is not None:
        return {**base, "status": "failed", "reason": reason, "returncode": result.returncode,
                "log_tail": log_tail(log_path), **extra}
    return {**cast("dict[str, Any]", clean), **base}  # set: check_output gave no reason


def run_in_store(
    job: Job,
    root: Path | str,
    tmp_name: str,
    owner: Mapping[str, Any],
    canceller: Canceller | None = None,
) -> dict[str, Any]:
    """Run ``job`` in ``root/runs/<tmp_name>`` and commit it onto its final folder; return its record.

    Used by the local pool and, on shared storage, by dask workers (so a run finished on a worker is
    kept even if the client dies).
    """
    root = Path(root)
    tmp = store.runs_dir(root) / tmp_name
    tmp.mkdir()
    try:
        store.write_owner(tmp, owner)

        def note_engine(pid: int) -> None:
            store.write_owner(tmp, {**owner, "engine_host": socket.gethostname(), "engine_pid": pid})

        record = execute(job, tmp, canceller, note_engine)
        return store.finalize(tmp, store.run_path(root, job.key), record)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _run_one(job: Job, root: Path, owner: Mapping[str, Any], canceller: Canceller) -> dict[str, Any]:
    if canceller.cancelled:
        raise Cancelled()
    tmp_name = store.new_tmp_name(job.key)
    try:
        return run_in_store(job, root, tmp_name, owner, canceller)
    finally:
        store.release_tmp_name(tmp_name)


def check_engines(jobs: Sequence[Job]) -> None:
    """Fail early, before anything starts, if an engine executable is missing."""
    for exe in sorted({job.argv[0] for job in jobs}):
        found = exe if os.path.isabs(exe) else shutil.which(exe)
        if not found or not os.path.isfile(found) or not os.access(found, os.X_OK):
            raise EngineError(f"engine executable not found or not executable: {exe} "
                              "(build the engine or fix its path in the run spec)")


def run_pool(
    jobs: Sequence[Job],
    root: Path,
    n_jobs: int,
    on_done: Callable[[Job, dict[str, Any]], None],
) -> None:
    """Run ``jobs`` (distinct keys) with at most ``n_jobs`` engines at once, calling ``on_done`` per run.

    On Ctrl-C (or any error) running engines are killed, their temp folders removed, queued jobs
    dropped, and the exception re-raised; committed runs stay.
    """
    if not jobs:
        return
    canceller = Canceller()
    owner = store.owner_info()
    pool = ThreadPoolExecutor(max_workers=max(1, min(int(n_jobs), len(jobs))), thread_name_prefix="calib-run")
    futures = {}
    try:
        for job in jobs:
            futures[pool.submit(_run_one, job, root, owner, canceller)] = job
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            for fut in done:
                try:
                    record = fut.result()
                except OSError as exc:
                    job = futures[fut]
                    raise CalibError(f"run {job.key[:store.KEY_CHARS]} could not be stored under {root}: {exc}") from exc
                on_done(futures[fut], record)
    except BaseException:
        canceller.cancel()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
