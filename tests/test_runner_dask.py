"""Campaign runner on a real dask.distributed LocalCluster (2 worker processes), both storage modes."""

from __future__ import annotations

import _thread
import json
import signal
import threading
import time
from pathlib import Path

import pytest

from calib.run import run_jobs, store
from tests.fake_engine import invocations, make_job

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", silence_logs=40) as cluster:
        yield cluster.scheduler_address


@pytest.fixture
def sigint():
    """Make Ctrl-C raise KeyboardInterrupt even when SIGINT is ignored (e.g. a background job)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def starts(inv: Path, tag: str | None = None) -> list[list[str]]:
    return [line for line in invocations(inv) if line[0] == "start" and (tag is None or line[1] == tag)]


def no_tmp(root: Path) -> bool:
    return not any(p.name.startswith(".tmp-") for p in (root / "runs").iterdir())


@pytest.mark.parametrize("shared", [True, False], ids=["shared-storage", "shipped-back"])
def test_dask_runs_reuses_and_reports_failures(tmp_path, scheduler, shared):
    root, inv = tmp_path / "root", tmp_path / "inv.log"
    jobs = [make_job(f"j{i}", inv, sleep=0.2, f=float(i)) for i in range(4)]
    jobs += [make_job("crash", inv, mode="crash"), make_job("garbage", inv, mode="garbage"), jobs[0]]
    report = run_jobs(jobs, root, scheduler=scheduler, quiet=True, shared_storage=shared)
    assert report.counts == {"done": 4, "reused": 1, "failed": 2}
    assert list(report.rows["status"]) == ["ok"] * 4 + ["failed", "failed", "reused"]
    assert list(report.rows["f_max_N"][:4]) == [0.0, 1.0, 2.0, 3.0]
    rows = report.rows.set_index("tag")
    assert rows.loc["crash", "reason"] == "exit code 3: Segmentation fault (simulated)"
    assert rows.loc["garbage", "reason"].startswith("out.json is not valid JSON")
    for job in jobs[:4]:
        folder = store.run_path(root, job.key)
        assert json.loads((folder / "summary.json").read_text())["key"] == job.key
        assert (folder / "params.json").read_text() == job.files["params.json"]
        assert (folder / "out.json").exists() and (folder / "log.txt").read_text().startswith("fake engine")
    assert (Path(rows.loc["crash", "run_dir"]) / "log.txt").read_text().strip().endswith("(simulated)")
    assert len(starts(inv)) == 6 and no_tmp(root)
    again = run_jobs(jobs, root, scheduler=scheduler, quiet=True, shared_storage=shared, retry_failed=False)
    assert again.counts == {"done": 0, "reused": 5, "failed": 2} and len(starts(inv)) == 6


def test_dask_ctrl_c_kills_engines_on_workers(tmp_path, scheduler, sigint):
    root, inv = tmp_path / "root", tmp_path / "inv.log"
    jobs = [make_job(f"hang{i}", inv, mode="hang") for i in range(2)]

    def interrupt() -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(starts(inv)) < 2:
            time.sleep(0.05)
        _thread.interrupt_main()

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        run_jobs(jobs, root, scheduler=scheduler, quiet=True)
    pids = [int(line[2]) for line in starts(inv)]
    assert len(pids) == 2
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (any(store.pid_alive(p) for p in pids) or not no_tmp(root)):
        time.sleep(0.05)
    assert not any(store.pid_alive(p) for p in pids) and no_tmp(root)
