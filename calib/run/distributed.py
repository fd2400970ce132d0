"""Run jobs on an existing dask.distributed cluster (``scheduler="tcp://host:port"``).

Each job becomes one dask task that runs the engine subprocess on a worker, so set the workers'
threads to the number of engines a machine should run at once (``dask worker --nthreads 1`` for an
engine that uses every core through MPI). Workers need calib, and every job's parser, importable.

Two ways of getting the run folder into ``root``:

* ``shared_storage=True`` (default): ``root`` must be on storage every worker sees *at the same path*
  (NFS, Lustre...). The worker runs in ``root/runs/.tmp-*`` and commits the run folder itself, so runs
  finished on workers are kept even if the client dies. This is checked before anything is submitted.
* ``shared_storage=False``: the worker runs in its own temp dir and ships the whole folder back as
  ``{relative path: bytes}``; the client writes it into ``root``. Fine for small outputs; for large
  dumps prefer shared storage (everything travels through the scheduler connection).

Ctrl-C cancels queued tasks and sets a dask Event that the running tasks watch, so their engines are
killed too.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

from calib.errors import CalibError
from calib.model.job import Job
from calib.run import local, store

_CANCEL_POLL_S = 0.5


@contextmanager
def _watch_cancel(event_name: str | None) -> Iterator[local.Canceller]:
    """A Canceller pulled when the client sets the dask Event ``event_name`` (best effort)."""
    canceller = local.Canceller()
    done = threading.Event()
    if event_name:
        try:
            from distributed import Event, get_client

            event = Event(event_name, client=get_client())
        except Exception:  # not inside a worker, or no scheduler: run without remote cancel
            event = None
        if event is not None:

            def watch() -> None:
                while not done.is_set():
                    try:
                        if event.wait(timeout=_CANCEL_POLL_S):
                            canceller.cancel()
                            return
                    except Exception:
                        return

            threading.Thread(target=watch, name="calib-cancel-watch", daemon=True).start()
    try:
        yield canceller
    finally:
        done.set()


def remote_shared(job: Job, root: str, tmp_name: str, owner: Mapping[str, Any], event_name: str | None) -> dict:
    """Worker task, shared storage: run and commit directly under ``root``."""
    with _watch_cancel(event_name) as canceller:
        return local.run_in_store(job, Path(root), tmp_name, owner, canceller)


def remote_detached(job: Job, event_name: str | None) -> tuple[dict, dict[str, bytes]]:
    """Worker task, no shared storage: run in a local temp dir, return (record, folder contents)."""
    with _watch_cancel(event_name) as canceller, tempfile.TemporaryDirectory(prefix="calib-run-") as tmp:
        record = local.execute(job, Path(tmp), canceller)
        return record, store.collect_files(Path(tmp))


def _sees_marker(path: str, token: str) -> bool:
    """Worker-side check that ``root`` is the same shared folder the client wrote ``token`` into."""
    try:
        return Path(path).read_text() == token
    except OSError:
        return False


def _check_shared(client: Any, root: Path) -> None:
    """CalibError unless every worker sees ``root`` (shared storage at the same path)."""
    token = uuid.uuid4().hex
    marker = store.runs_dir(root) / f".calib-probe-{token}"
    marker.write_text(token)
    try:
        seen = client.run(_sees_marker, str(marker), token)
    finally:
        marker.unlink(missing_ok=True)
    blind = sorted(w for w, ok in seen.items() if not ok)
    if blind:  # (no workers yet, e.g. an adaptive cluster: nothing to check, tasks will wait)
        raise CalibError(f"dask workers {', '.join(blind)} cannot see {root}: put root on storage shared "
                         "by all workers at the same path, or use shared_storage=False")


def _connect(scheduler: Any) -> tuple[Any, bool]:
    """A Client for ``scheduler`` (an address, or an existing Client); True if we own it."""
    from distributed import Client

    if isinstance(scheduler, Client):
        return scheduler, False
    try:
        return Client(scheduler, timeout="15s"), True
    except (OSError, TimeoutError, ValueError) as exc:
        raise CalibError(f"cannot connect to the dask scheduler at {scheduler}: {exc}; "
                         "start it (dask scheduler) or run without a scheduler") from None


def _infra_failure(job: Job, exc: BaseException, shared_storage: bool) -> dict[str, Any]:
    """A failed record for a task that died for reasons outside the run (never stored: retried next time)."""
    hint = " (is root on storage shared by the workers?)" if shared_storage and isinstance(exc, OSError) else ""
    return {"status": "failed", "reason": f"dask task failed: {type(exc).__name__}: {exc}"[:400] + hint,
            "wall_s": float("nan"), "key": job.key, "seed": job.seed, "label": dict(job.label)}


def run_cluster(
    jobs: Sequence[Job],
    root: Path,
    scheduler: Any,
    on_done: Callable[[Job, dict[str, Any]], None],
    shared_storage: bool = True,
) -> None:
    """Submit ``jobs`` (distinct keys) to the cluster and call ``on_done`` as each run completes."""
    if not jobs:
        return
    from distributed import Event, as_completed

    client, owned = _connect(scheduler)
    event_name = f"calib-cancel-{uuid.uuid4().hex}"
    owner = store.owner_info()
    pending: dict[Any, tuple[Job, str | None]] = {}
    try:
        if shared_storage:
            _check_shared(client, root)
        for job in jobs:
            task_key = f"calib-run-{job.key[:store.KEY_CHARS]}-{uuid.uuid4().hex[:8]}"
            if shared_storage:
                tmp_name = store.new_tmp_name(job.key)
                fut = client.submit(remote_shared, job, str(root), tmp_name, owner, event_name,
                                    key=task_key, pure=False)
            else:
                tmp_name = None
                fut = client.submit(remote_detached, job, event_name, key=task_key, pure=False)
            pending[fut] = (job, tmp_name)
        for fut in as_completed(list(pending)):
            job, tmp_name = pending[fut]
            try:
                result = fut.result()
            except Exception as exc:
                result, record = None, _infra_failure(job, exc, shared_storage)
                if tmp_name:
                    shutil.rmtree(store.runs_dir(root) / tmp_name, ignore_errors=True)
            else:
                record = result if shared_storage else _store_detached(job, root, owner, *result)
            del pending[fut], result
            fut.release()  # let the workers drop the result (shipped folders can be large)
            if tmp_name:
                store.release_tmp_name(tmp_name)
            on_done(job, record)
    except BaseException:
        try:
            Event(event_name, client=client).set()
            client.cancel(list(pending))
        except Exception:
            pass
        raise
    finally:
        for _, tmp_name in pending.values():
            if tmp_name:
                store.release_tmp_name(tmp_name)
        if owned:
            client.close()


def _store_detached(job: Job, root: Path, owner: Mapping[str, Any], record: dict, files: dict[str, bytes]) -> dict:
    """Write a folder shipped back by a worker into root and commit it like a local run."""
    tmp_name = store.new_tmp_name(job.key)
    tmp = store.runs_dir(root) / tmp_name
    try:
        tmp.mkdir()
        store.write_owner(tmp, owner)
        store.materialize(tmp, files)
        return store.finalize(tmp, store.run_path(root, job.key), record)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        store.release_tmp_name(tmp_name)
