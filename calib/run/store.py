"""The run store: content-addressed run folders under ``root/runs`` that survive kill -9.

Layout::

    root/runs/<key[:20]>/                 a finished run: summary.json (ok) or failed.json, log.txt, outputs
    root/runs/.tmp-<key[:20]>-<pid>-<n>/  a run in progress (pid = the process that owns the campaign)

A run executes in its temp folder and is renamed onto its final name only once its summary/failure
record is written (atomically), so a final folder is always complete and a temp folder never counts
as done. Temp folders whose owner died are removed (and their orphaned engine killed) on the next call.
"""

from __future__ import annotations

import errno
import itertools
import json
import os
import re
import shutil
import signal
import socket
import threading
import time
from pathlib import Path
from typing import Any, Mapping

from calib.io import atomic_write_bytes, fsync_dir

RUNS = "runs"
SUMMARY = "summary.json"
FAILED = "failed.json"
OWNER = ".calib-owner.json"
LOG = "log.txt"
KEY_CHARS = 20

_TMP_RE = re.compile(r"^\.tmp-([0-9a-f]{%d})-(\d+)-(\d+)(-old\d*)?$" % KEY_CHARS)
_counter = itertools.count()
_active: set[str] = set()
_active_lock = threading.Lock()


def runs_dir(root: Path) -> Path:
    """Folder holding every run folder of a store."""
    return Path(root) / RUNS


def run_path(root: Path, key: str) -> Path:
    """Final folder of the run with this key."""
    return runs_dir(root) / key[:KEY_CHARS]


def new_tmp_name(key: str) -> str:
    """Reserve a fresh temp folder name for a run of this process (kept safe from stale cleanup)."""
    name = f".tmp-{key[:KEY_CHARS]}-{os.getpid()}-{next(_counter)}"
    with _active_lock:
        _active.add(name)
    return name


def release_tmp_name(name: str) -> None:
    """Forget a temp name once its folder is committed or removed."""
    with _active_lock:
        _active.discard(name)


def owner_info() -> dict[str, Any]:
    """Who owns temp folders created now: lets a later call tell live runs from dead ones."""
    return {"host": socket.gethostname(), "pid": os.getpid()}


# ---------------------------------------------------------------- records


def dumps(obj: Any) -> str:
    """JSON text for records (NaN allowed: a failed run may carry one)."""
    return json.dumps(obj, indent=2, allow_nan=True, ensure_ascii=False) + "\n"


def atomic_write_json(path: Path, obj: Any, fsync: bool = True) -> None:
    """A record as JSON (``dumps``): serialised first (so a bad value leaves nothing behind), then written
    atomically (calib.io.atomic_write_bytes)."""
    atomic_write_bytes(path, dumps(obj).encode("utf-8"), fsync=fsync)


def write_owner(folder: Path, info: Mapping[str, Any]) -> None:
    """Record who runs in a temp folder (no fsync: it only matters while the machine is up)."""
    atomic_write_json(Path(folder) / OWNER, dict(info), fsync=False)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return None


# ---------------------------------------------------------------- records


def read_record(final: Path, key: str) -> dict[str, Any] | None:
    """The stored outcome of a run folder: its ok summary, its failure, or None if absent/unusable."""
    summary = _read_json(Path(final) / SUMMARY)
    if isinstance(summary, dict) and summary.get("key") == key and summary.get("status") == "ok":
        return summary
    failed = _read_json(Path(final) / FAILED)
    if isinstance(failed, dict) and failed.get("key") == key:
        return {**failed, "status": "failed"}
    return None


def finalize(tmp: Path, final: Path, record: Mapping[str, Any]) -> dict[str, Any]:
    """Write the run's record into its temp folder and commit it; return the record now stored."""
    record = dict(record)
    name = SUMMARY if record.get("status") == "ok" else FAILED
    atomic_write_json(Path(tmp) / name, record)
    try:
        (Path(tmp) / OWNER).unlink()
    except FileNotFoundError:
        pass
    return commit(Path(tmp), Path(final), record)


def commit(tmp: Path, final: Path, record: Mapping[str, Any]) -> dict[str, Any]:
    """Rename a finished temp folder onto its final name.

    If a good run already sits there (another campaign won the race) it is kept and ours dropped;
    a stored failure or an unusable folder is moved aside first and then deleted.
    """
    key = record["key"]
    aside: list[Path] = []
    try:
        for attempt in itertools.count():
            try:
                os.rename(tmp, final)
                fsync_dir(final.parent)
                return dict(record)
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or attempt >= 10:
                    raise
            existing = read_record(final, key)
            if existing is not None and existing.get("status") == "ok":
                shutil.rmtree(tmp, ignore_errors=True)
                return existing
            old = final.with_name(f"{tmp.name}-old{attempt or ''}")
            try:
                os.rename(final, old)
                aside.append(old)
            except FileNotFoundError:
                pass  # someone else moved it meanwhile: just try again
    finally:
        for old in aside:
            shutil.rmtree(old, ignore_errors=True)
    raise AssertionError("unreachable")


# ---------------------------------------------------------------- shipping folders


def collect_files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` as relative posix path -> bytes (for runs done off shared storage)."""
    folder = Path(folder)
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != OWNER
    }


def materialize(folder: Path, files: Mapping[str, bytes]) -> None:
    """Recreate shipped files inside ``folder``, refusing paths that would escape it."""
    folder = Path(folder)
    base = folder.resolve()
    for rel, data in files.items():
        target = (folder / rel).resolve()
        if base != target and base not in target.parents:
            raise ValueError(f"refusing to write {rel!r} outside {folder}")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


# ---------------------------------------------------------------- stale temp folders


def pid_alive(pid: int) -> bool:
    """True if a process with this pid exists on this machine and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _kill_orphan(folder: Path, owner: Mapping[str, Any] | None) -> None:
    """Kill an engine left running by a dead campaign, if it provably still works in ``folder``."""
    if not owner or owner.get("engine_host") != socket.gethostname():
        return
    pid = owner.get("engine_pid")
    if not isinstance(pid, int) or pid <= 1:
        return
    try:
        cwd = os.readlink(f"/proc/{pid}/cwd")
    except OSError:
        return  # gone, not ours, or no /proc: leave it alone
    if os.path.realpath(cwd) != os.path.realpath(folder):
        return  # the pid was reused by an unrelated process
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        pass


def clean_stale(root: Path) -> list[str]:
    """Remove temp folders whose owning process is gone; return their names.

    A folder is kept while its owner lives (another campaign sharing root) or belongs to another
    host (it cannot be judged from here), and while this process still uses it.
    """
    removed: list[str] = []
    folder = runs_dir(root)
    try:
        entries = list(folder.iterdir())
    except FileNotFoundError:
        return removed
    me, host = os.getpid(), socket.gethostname()
    for entry in entries:
        if entry.name.startswith(".calib-probe-"):  # shared-storage probes of a killed client
            try:
                if time.time() - entry.stat().st_mtime > 3600:
                    entry.unlink()
            except OSError:
                pass
            continue
        match = _TMP_RE.match(entry.name)
        if not match or not entry.is_dir():
            continue
        pid = int(match.group(2))
        owner = _read_json(entry / OWNER)
        owner = owner if isinstance(owner, dict) else None
        if owner and owner.get("host") not in (None, host):
            continue
        if pid == me:
            with _active_lock:
                if entry.name.rsplit("-old", 1)[0] in _active:
                    continue
        elif pid_alive(pid):
            continue
        _kill_orphan(entry, owner)
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry.name)
    return removed
