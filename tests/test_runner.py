"""Campaign runner (calib.run) on the local pool, driven by the fake engine in tests/fake_engine.py."""

from __future__ import annotations

import _thread
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from calib.errors import EngineError, SpecError
from calib.run import Job, run_jobs, store, write_results
from tests.fake_engine import ENGINE, PARSER, invocations, make_job

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def inv(tmp_path: Path) -> Path:
    return tmp_path / "invocations.log"


def starts(inv: Path, tag: str | None = None) -> list[list[str]]:
    return [line for line in invocations(inv) if line[0] == "start" and (tag is None or line[1] == tag)]


def tmp_dirs(root: Path) -> list[str]:
    return sorted(p.name for p in (root / "runs").iterdir() if p.name.startswith(".tmp-"))


def final_dirs(root: Path) -> set[str]:
    return {p.name for p in (root / "runs").iterdir() if not p.name.startswith(".") and (p / "summary.json").exists()}


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def wait_until(cond, timeout: float = 20.0, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return False


@pytest.fixture
def sigint():
    """Make Ctrl-C raise KeyboardInterrupt even when SIGINT is ignored (e.g. a background job)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


# ------------------------------------------------------------------ Job and key


def test_key_hashes_content_not_label_stage_or_engine_path():
    base = make_job("a")
    same = Job(stage="ccd", label={"x": 1}, seed=base.seed, files=dict(base.files),
               argv=("/elsewhere/python", *base.argv[1:]), parser=base.parser, engine_id=base.engine_id,
               timeout_s=5)
    assert same.key == base.key and len(base.key) == 64
    changed = [
        make_job("b"),                                   # files
        make_job("a", seed=2),                           # seed
        make_job("a", engine_id="fake-2"),               # engine build
        make_job("a", parser="tests.fake_engine:parse_crash"),
        Job(stage="run", label={}, seed=1, files=dict(base.files), argv=(*base.argv, "-echo", "screen"),
            parser=base.parser, engine_id=base.engine_id),  # argv[1:]
    ]
    assert len({j.key for j in changed} | {base.key}) == len(changed) + 1


def test_job_is_picklable_hashable_and_copies_its_inputs():
    files = {"params.json": "{}"}
    job = Job(stage="run", label={"a": 1}, seed=1, files=files, argv=("/bin/true",), parser=PARSER, engine_id="e")
    key = job.key
    files["params.json"] = "changed"
    assert job.files["params.json"] == "{}" and job.key == key
    again = pickle.loads(pickle.dumps(job))
    assert again == job and again.key == key and len({job, again}) == 1


@pytest.mark.parametrize("parser", ["calib.model.simulate:parse_run", "calib.simulate:parse_run"])
def test_key_recipe_is_unchanged(parser):
    """The run store is addressed by this recipe: a changed one would lose every run stored before. The parser of
    calib's model is keyed by its path before calib/model/ (calib.simulate), so runs stored then are found."""
    from calib.model.job import job_key

    key = job_key({"cut.in": "run 1\n", "straw.data": "x"}, ("-in", "cut.in"),
                  "calib-lmp-0123456789abcdef+liggghts-3.8.0+repack1-9", 7, parser)
    assert key == "0ac01a50b223101e19cf258269326ff14ca5026362ff9f78cc1dcb5e90dd0f49"


def _lattice_packing(d_mm: float, length_mm: float, dp_mm: float):
    """Spheres on a cubic lattice of pitch dp inside the straw: a packing made without the engine or a block."""
    import numpy as np

    from calib.model.pack import Packing

    r, h = (d_mm - dp_mm) / 2, (length_mm - dp_mm) / 2
    g = np.arange(-h, h + 1e-9, dp_mm)
    pts = np.array([(x, y, z) for x in g for y in g if abs(y) <= r for z in g if y * y + z * z <= r * r]) * 1e-3
    info = {"particles": len(pts), "solid_fraction": 0.5, "solid_fraction_core": 0.5}
    return Packing(pts, np.full(len(pts), dp_mm / 2 * 1e-3), info, Path("."))


def test_a_rendered_job_gets_its_engine_when_it_runs_with_the_key_runs_were_stored_under(tmp_path, monkeypatch):
    """build_job renders the deck without the engine; run_jobs gives the job the build (here CALIB_ENGINE) and its
    id, and its key is the key of the job build_job made when it put the engine in itself, so a run stored under
    that key is found (reused, the engine never started: it is not even executable)."""
    from calib.model import engine, simulate, spec
    from calib.run import with_engine

    def no_engine(*a, **k):
        raise AssertionError("rendering a deck looked for the engine")

    s = spec.load(REPO / "campaigns" / "tiny_explicit.toml")
    with monkeypatch.context() as m:
        m.setattr(engine, "calib_lmp", no_engine)
        m.setattr(engine, "engine_id", no_engine)
        job = simulate.build_job(s, packing=_lattice_packing(6.0, 16.0, 1.0))
    assert job.needs_engine and job.argv[1:] == ("-in", "cut.in")
    with pytest.raises(RuntimeError, match="no engine yet"):
        job.key
    exe = tmp_path / "calib-lmp-build"
    exe.write_text("not run\n")
    monkeypatch.setenv("CALIB_ENGINE", str(exe))
    [ready] = with_engine([job])
    stored = Job(stage="run", label={}, seed=1, files=dict(job.files), argv=(str(exe), "-in", "cut.in"),
                 parser=simulate.PARSER, engine_id=engine.engine_id(exe), timeout_s=job.timeout_s)
    assert ready == stored and ready.key == stored.key and not ready.needs_engine
    root = tmp_path / "store"
    folder = store.run_path(root, stored.key)
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"status": "ok", "key": stored.key, "seed": 1, "f_max_N": 2.5}))
    report = run_jobs([job], root, n_jobs=1, quiet=True)
    assert list(report.rows["status"]) == ["reused"] and report.rows["f_max_N"].iloc[0] == 2.5


@pytest.mark.parametrize("values, key", [
    ({}, "77018bdc78e074b9d8245afbf4f5ee54920dffdcee8c190ea28559e8b31ec435"),
    ({"seed": 7}, "a48b1f8c0ff3560f4cc0035e92bb957e5e090731807f422b5a068c229fbd4896"),
    ({"pb_duct": 2.0}, "de0a8c611f2865439a3fdbdf7c68337ab03576fdf9b457774d52b9aca09a9d79"),
])
def test_stored_runs_keep_their_keys(values, key):
    """Jobs of the tiny campaign (a fixed packing, a fixed engine build) keep the keys their runs were stored under
    whatever calib's modules are called, so a store made by an earlier calib is still found. A new spec key enters
    every job's params.json and spec.toml, so it changes these keys (as a new engine build does): re-pinned when
    [run].spin_inertia_mul, [blade].approach, the contact and bond shear damping keys, [bond].implicit_every,
    implicit_sweeps and [contact].contact_dashpot were added."""
    from calib.model import simulate, spec

    s = spec.load(REPO / "campaigns" / "tiny_explicit.toml").with_values(values)
    job = simulate.build_job(s, packing=_lattice_packing(6.0, 16.0, 1.0))
    assert job.with_engine("/opt/calib-lmp", "calib-lmp-0123456789abcdef").key == key


@pytest.mark.parametrize("change", [
    {"files": {"../escape.in": ""}}, {"files": {"/abs.in": ""}}, {"files": {"log.txt": ""}},
    {"files": {"a.in": b"bytes"}}, {"parser": "no_colon"}, {"seed": "1"}, {"timeout_s": 0},
    {"argv": ()}, {"label": {"x": object()}}, {"stage": ""},
])
def test_job_rejects_bad_specs(change):
    spec = dict(stage="run", label={}, seed=1, files={"in.deck": ""}, argv=("/bin/true",), parser=PARSER,
                engine_id="e")
    spec.update(change)
    with pytest.raises(SpecError):
        Job(**spec)


# ------------------------------------------------------------------ cache, duplicates


def test_second_call_reuses_everything_without_starting_the_engine(tmp_path, inv):
    root = tmp_path / "root"
    jobs = [make_job(t, inv, f=i + 1.0) for i, t in enumerate("abc")]
    first = run_jobs(jobs, root, n_jobs=3, quiet=True)
    assert first.counts == {"done": 3, "reused": 0, "failed": 0}
    assert len(starts(inv)) == 3
    summary = json.loads((store.run_path(root, jobs[1].key) / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["key"] == jobs[1].key and summary["seed"] == 1
    assert summary["label"] == {"tag": "b"} and summary["f_max_N"] == 2.0 and summary["wall_s"] > 0
    second = run_jobs(jobs, root, n_jobs=3, quiet=True)
    assert second.counts == {"done": 0, "reused": 3, "failed": 0}
    assert list(second.rows["status"]) == ["reused"] * 3
    assert list(second.rows["f_max_N"]) == [1.0, 2.0, 3.0]
    assert len(starts(inv)) == 3  # no engine started the second time


def test_reuse_across_stages_keeps_each_rows_own_stage_and_label(tmp_path, inv):
    root = tmp_path / "root"
    run_jobs([make_job("a", inv, stage="single-factor", label={"x": 1.0})], root, quiet=True)
    report = run_jobs([make_job("a", inv, stage="verify", label={"y": "best"})], root, quiet=True)
    assert report.counts["reused"] == 1 and len(starts(inv)) == 1
    row = report.rows.iloc[0]
    assert row["stage"] == "verify" and row["y"] == "best"


def test_identical_jobs_in_one_list_run_once(tmp_path, inv):
    a, b = make_job("a", inv), make_job("b", inv)
    a_again = make_job("a", inv, stage="ccd", label={"point": "centre"})
    report = run_jobs([a, a, b, a_again], tmp_path / "root", n_jobs=4, quiet=True)
    assert len(starts(inv, "a")) == 1 and len(starts(inv, "b")) == 1
    assert list(report.rows["status"]) == ["ok", "reused", "ok", "reused"]
    assert report.counts == {"done": 2, "reused": 2, "failed": 0}
    assert list(report.rows["stage"]) == ["run", "run", "run", "ccd"]


def test_concurrent_campaigns_sharing_root_store_each_run_once(tmp_path, inv):
    root = tmp_path / "root"
    jobs = [make_job(t, inv, sleep=0.2) for t in "abcd"]
    reports = [None, None]

    def campaign(i: int) -> None:
        reports[i] = run_jobs(jobs, root, n_jobs=2, quiet=True)

    threads = [threading.Thread(target=campaign, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for report in reports:
        assert report.counts["failed"] == 0 and report.rows["f_max_N"].eq(1.5).all()
    assert final_dirs(root) == {j.key[:20] for j in jobs} and tmp_dirs(root) == []
    assert sorted(p.name for p in (root / "runs").iterdir()) == sorted(j.key[:20] for j in jobs)


# ------------------------------------------------------------------ failures


def test_each_failure_gives_a_failed_row_with_its_reason_and_others_succeed(tmp_path, inv):
    root = tmp_path / "root"
    expected = {
        "crash": "exit code 3: Segmentation fault (simulated)",
        "signal": "exit code -9 (SIGKILL): fake engine signal mode=signal",
        "error_line": "ERROR: Lost atoms: original 100 current 99 (fix_wall.cpp:42)",
        "garbage": "out.json is not valid JSON",
        "nan": "f_max_N is not finite (nan)",
        "inf": "f_max_N is not finite (inf)",
    }
    jobs = [make_job("ok1", inv)] + [make_job(mode, inv, mode=mode) for mode in expected] + [make_job("ok2", inv)]
    jobs.append(make_job("buggy", inv, parser="tests.fake_engine:parse_crash"))
    report = run_jobs(jobs, root, n_jobs=4, quiet=True)
    rows = report.rows.set_index("tag")
    assert rows.loc["ok1", "status"] == "ok" and rows.loc["ok2", "status"] == "ok"
    for mode, reason in expected.items():
        assert rows.loc[mode, "status"] == "failed"
        assert rows.loc[mode, "reason"].startswith(reason), (mode, rows.loc[mode, "reason"])
        folder = Path(rows.loc[mode, "run_dir"])
        failed = json.loads((folder / "failed.json").read_text())
        assert failed["status"] == "failed" and failed["reason"] == rows.loc[mode, "reason"]
        assert (folder / "log.txt").read_text().startswith(f"fake engine {mode}")
        assert not (folder / "summary.json").exists()
    assert rows.loc["buggy", "reason"].startswith("parser tests.fake_engine:parse_crash crashed: ZeroDivisionError")
    assert report.counts == {"done": 2, "reused": 0, "failed": len(expected) + 1}
    assert [s is None for s in report.summaries] == [False] + [True] * len(expected) + [False, True]
    assert tmp_dirs(root) == []


def test_failed_runs_are_retried_unless_told_not_to(tmp_path, inv):
    root = tmp_path / "root"
    job = make_job("flaky", inv, mode="flaky", flag=tmp_path / "flag")
    assert run_jobs([job], root, quiet=True).counts["failed"] == 1
    kept = run_jobs([job], root, quiet=True, retry_failed=False)
    assert kept.counts["failed"] == 1 and kept.rows.loc[0, "reason"].startswith("exit code 1: first attempt fails")
    assert len(starts(inv)) == 1
    retried = run_jobs([job], root, quiet=True)
    assert retried.counts == {"done": 1, "reused": 0, "failed": 0} and len(starts(inv)) == 2
    folder = store.run_path(root, job.key)
    assert (folder / "summary.json").exists() and not (folder / "failed.json").exists()
    assert [p.name for p in (root / "runs").iterdir()] == [folder.name]


def test_timeout_kills_the_whole_process_group_quickly(tmp_path, inv):
    root = tmp_path / "root"
    hang = make_job("hang", inv, mode="spawn_child", timeout_s=0.5)
    t0 = time.monotonic()
    report = run_jobs([hang, make_job("ok", inv)], root, n_jobs=2, quiet=True)
    assert time.monotonic() - t0 < 4.0
    row = report.rows.set_index("tag").loc["hang"]
    assert row["status"] == "failed" and row["reason"] == "timeout after 0.5 s"
    assert 0.5 <= row["wall_s"] < 3.0
    child = int((Path(row["run_dir"]) / "child.pid").read_text())
    engine = int(starts(inv, "hang")[0][2])
    assert wait_until(lambda: not store.pid_alive(child) and not store.pid_alive(engine), timeout=3.0)
    assert report.rows.set_index("tag").loc["ok", "status"] == "ok"


def test_ctrl_c_kills_running_engines_and_keeps_finished_runs(tmp_path, inv, sigint):
    root = tmp_path / "root"
    fast = make_job("fast", inv, sleep=0.1)
    hangs = [make_job(f"hang{i}", inv, mode="hang") for i in range(2)]

    def interrupt() -> None:
        wait_until(lambda: (store.run_path(root, fast.key) / "summary.json").exists() and len(starts(inv)) >= 3)
        _thread.interrupt_main()

    threading.Thread(target=interrupt, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_jobs([fast, *hangs], root, n_jobs=3, quiet=True)
    assert time.monotonic() - t0 < 10
    pids = [int(line[2]) for line in starts(inv) if line[1].startswith("hang")]
    assert len(pids) == 2 and not any(store.pid_alive(p) for p in pids)
    assert final_dirs(root) == {fast.key[:20]}
    assert not any(store.run_path(root, h.key).exists() for h in hangs)
    assert tmp_dirs(root) == []


# ------------------------------------------------------------------ crash safety


def test_resume_after_sigkill_of_the_whole_campaign(tmp_path, inv):
    root = tmp_path / "root"
    code = textwrap.dedent(f"""
        from pathlib import Path
        from calib.run import run_jobs
        from tests.fake_engine import make_job
        jobs = [make_job(f"j{{i}}", {str(inv)!r}, sleep=0.5) for i in range(8)]
        run_jobs(jobs, Path({str(root)!r}), n_jobs=2, quiet=True)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env, stderr=subprocess.DEVNULL)
    try:
        # kill once 2+ runs are committed and another engine is mid-run (it becomes an orphan)
        assert wait_until(lambda: (root / "runs").exists() and len(final_dirs(root)) >= 2
                          and len(starts(inv)) > len(final_dirs(root)), timeout=30)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    done_before = final_dirs(root)
    assert 2 <= len(done_before) < 8

    jobs = [make_job(f"j{i}", inv, sleep=0.5) for i in range(8)]
    report = run_jobs(jobs, root, n_jobs=2, quiet=True)
    assert report.counts == {"done": 8 - len(done_before), "reused": len(done_before), "failed": 0}
    assert {k[:20] for k in report.rows.loc[report.rows["status"] == "reused", "key"]} == done_before
    assert final_dirs(root) == {j.key[:20] for j in jobs}
    for job in jobs:
        summary = json.loads((store.run_path(root, job.key) / "summary.json").read_text())
        assert summary["key"] == job.key and summary["f_max_N"] == 1.5
        n = len(starts(inv, job.label["tag"]))
        assert n == 1 if job.key[:20] in done_before else 1 <= n <= 2, (job.label, n)
    assert tmp_dirs(root) == []
    assert not any(store.pid_alive(int(line[2])) for line in starts(inv))  # no orphan engine left


def test_atomic_json_write_leaves_old_content_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    store.atomic_write_json(target, {"status": "ok", "v": 1})
    with pytest.raises(TypeError):
        store.atomic_write_json(target, {"v": object()})

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError):
        store.atomic_write_json(target, {"status": "ok", "v": 2})
    assert json.loads(target.read_text()) == {"status": "ok", "v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_stale_temp_folders_and_incomplete_runs_are_not_taken_as_done(tmp_path, inv):
    root = tmp_path / "root"
    job, other = make_job("a", inv), make_job("b", inv)
    runs = root / "runs"
    stale = runs / f".tmp-{job.key[:20]}-{dead_pid()}-0"
    stale.mkdir(parents=True)
    (stale / "summary.json").write_text(json.dumps({"status": "ok", "key": job.key}))
    live = runs / f".tmp-{other.key[:20]}-{os.getppid()}-7"  # owned by a live process: left alone
    live.mkdir()
    half = store.run_path(root, other.key)  # a final folder without summary.json (hand-made, say)
    half.mkdir()
    (half / "log.txt").write_text("partial")
    report = run_jobs([job, other], root, quiet=True)
    assert report.counts == {"done": 2, "reused": 0, "failed": 0} and len(starts(inv)) == 2
    assert tmp_dirs(root) == [live.name]
    assert (half / "summary.json").exists()


def test_orphaned_engine_of_a_dead_campaign_is_killed(tmp_path):
    root = tmp_path / "root"
    folder = root / "runs" / f".tmp-{'0' * 20}-{dead_pid()}-3"
    folder.mkdir(parents=True)
    orphan = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], cwd=folder,
                              start_new_session=True)
    host = socket.gethostname()
    store.write_owner(folder, {"host": host, "pid": 1, "engine_host": host, "engine_pid": orphan.pid})
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True)
    try:
        assert run_jobs([], root, quiet=True).counts == {"done": 0, "reused": 0, "failed": 0}
        assert orphan.wait(timeout=5) == -signal.SIGKILL
        assert not folder.exists() and bystander.poll() is None
    finally:
        for p in (orphan, bystander):
            p.kill()
            p.wait()


# ------------------------------------------------------------------ up-front errors, report, output


def test_missing_engine_or_parser_fails_before_anything_runs(tmp_path, inv):
    good = make_job("a", inv)
    no_engine = Job(stage="run", label={}, seed=1, files=dict(good.files), argv=("/nonexistent/lmp", ENGINE),
                    parser=PARSER, engine_id="e")
    with pytest.raises(EngineError, match="/nonexistent/lmp"):
        run_jobs([good, no_engine], tmp_path / "root", quiet=True)
    with pytest.raises(SpecError, match="no function"):
        run_jobs([make_job("b", inv, parser="tests.fake_engine:nope")], tmp_path / "root", quiet=True)
    with pytest.raises(SpecError, match="clashes"):
        run_jobs([make_job("c", inv, label={"status": 1})], tmp_path / "root", quiet=True)
    assert starts(inv) == []


def test_results_csv_columns_order_and_parquet(tmp_path, inv):
    jobs = [make_job("a", inv, stage="ccd", label={"E_GPa": 1.0, "mu": 0.3}, f=10.0),
            make_job("b", inv, mode="crash", stage="ccd", label={"E_GPa": 2.0, "mu": 0.4}),
            make_job("c", inv, stage="verify", label={"E_GPa": 1.5, "note": "best"}, f=12.0)]
    report = run_jobs(jobs, tmp_path / "root", quiet=True)
    paths = write_results(report, tmp_path / "out")
    frame = pd.read_csv(paths["csv"])
    assert list(frame.columns) == ["stage", "E_GPa", "mu", "note", "seed", "status", "reason", "f_max_N",
                                   "cut_complete", "wall_s", "run_dir", "key", "steps"]
    assert list(frame["status"]) == ["ok", "failed", "ok"]
    assert list(frame["E_GPa"]) == [1.0, 2.0, 1.5] and frame.loc[1, "reason"].startswith("exit code 3")
    assert frame.loc[0, "f_max_N"] == 10.0 and pd.isna(frame.loc[1, "f_max_N"])
    assert frame["key"].str.len().eq(64).all()
    parquet = pd.read_parquet(paths["parquet"])
    assert list(parquet.columns) == list(frame.columns) and len(parquet) == 3
    assert report.to_frame() is not report.rows and report.to_frame().equals(report.rows)
    assert list(report.failed["key"]) == [jobs[1].key]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["results.csv", "results.parquet"]


def test_quiet_logs_one_line_per_finished_run(tmp_path, inv, capfd):
    run_jobs([make_job("a", inv), make_job("b", inv, mode="crash")], tmp_path / "root", quiet=True)
    lines = [l for l in capfd.readouterr().err.splitlines() if l.startswith("calib run [")]
    assert len(lines) == 2 and any("FAILED" in l and "exit code 3" in l for l in lines)


def test_progress_bar_mode_runs(tmp_path, inv, capfd):
    report = run_jobs([make_job("a", inv), make_job("b", inv, mode="crash")], tmp_path / "root", quiet=False)
    assert report.counts == {"done": 1, "reused": 0, "failed": 1}
    err = capfd.readouterr().err
    assert "failed" in err and "exit code 3" in err


def test_each_engine_gets_its_own_mpi_session_directory_removed_after_it(tmp_path):
    """Open MPI 4 singletons that start together race to create one /tmp/ompi.<host>.<uid> (MPI_Init fails with
    'File exists'); each engine is given a private orte_tmpdir_base instead, gone once the engine has ended."""
    from calib.run.local import run_engine

    script = 'test -d "$OMPI_MCA_orte_tmpdir_base" && echo "$OMPI_MCA_orte_tmpdir_base"'
    seen = []
    for k in range(2):
        log = tmp_path / f"log{k}.txt"
        res = run_engine(["sh", "-c", script], tmp_path, log, timeout_s=30)
        assert res.returncode == 0, log.read_text()
        seen.append(log.read_text().strip())
    assert seen[0] != seen[1] and all(Path(d).name.startswith("calib-mpi-") for d in seen)
    assert not any(Path(d).exists() for d in seen)


def test_engines_start_as_isolated_singletons_unless_the_caller_says_otherwise(monkeypatch):
    """No orted and no network transports by default (a start in 0.08 s instead of 0.42 s, `make bench-start`);
    an OMPI_MCA_ value the caller's environment sets wins over calib's."""
    from calib.model import engine

    monkeypatch.delenv("OMPI_MCA_btl", raising=False)
    monkeypatch.setenv("OMPI_MCA_pml", "ucx")
    with engine.private_mpi_session() as env:
        assert env["OMPI_MCA_ess_singleton_isolated"] == "1" and env["OMPI_MCA_btl"] == "self"
        assert env["OMPI_MCA_pml"] == "ucx"


def test_jobs_0_keeps_every_core_busy_for_the_cuts_and_the_packings(monkeypatch, tmp_path: Path, inv: Path) -> None:
    """--jobs 0 (every verb's default) means one engine per core, in run_jobs and for simulate_rows' packings; it
    used to reach run_jobs as None, which ran one engine at a time."""
    from calib.model import campaign
    from calib.run import local
    from calib.run import rows as rowsmod
    from calib.run.execution import Execution

    seen: dict[str, int] = {}

    class Stop(Exception):
        pass

    def pool(todo, root, n, on_done):
        seen["pool"] = n
        raise Stop

    monkeypatch.setattr(os, "cpu_count", lambda: 7)
    monkeypatch.setattr(local, "run_pool", pool)
    for jobs, want in ((0, 7), (None, 7), (3, 3)):
        with pytest.raises(Stop):
            run_jobs([make_job("a", inv)], tmp_path / "root", n_jobs=jobs, quiet=True)
        assert seen.pop("pool") == want

    def packings(params, n_jobs=1, cache=None):
        seen["packings"] = n_jobs
        raise Stop

    monkeypatch.setattr(rowsmod, "make_packings", packings)
    camp = campaign.load(REPO / "campaigns" / "tiny_campaign.toml")
    for jobs, want in ((0, 7), (3, 3)):
        with pytest.raises(Stop):
            rowsmod.simulate_rows(camp, pd.DataFrame({"seed": [1, 2]}), "s", tmp_path, {},
                                  Execution(jobs=jobs, store=tmp_path, quiet=True))
        assert seen.pop("packings") == want
