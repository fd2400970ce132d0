"""No engine outlives calib: calib is SIGKILLed (as an out-of-memory killer or a batch scheduler's hard stop would)
while its engines cut, and within 5 s no process it started is left. The engines start as isolated Open MPI
singletons (calib.model.engine.SINGLETON_MPI): no orted helper runs beside them.

The processes of one calib are found by a tag in their environment (every child inherits calib's), not by name,
since other tests may run engines at the same time. An engine is forked by calib's pool threads, and the kernel's
parent-death signal fires when the forking *thread* ends: `test_an_engine_outlives_the_thread_that_asked_for_it`
checks that the end of such a thread does not kill its engine.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from calib.model import engine
from tests.test_loop_fakes import make_specimens

ROOT = Path(__file__).resolve().parents[1]
TAG = "CALIB_TEST_LIFETIME"
GONE_WITHIN_S = 5.0


def tagged(tag: str) -> dict[int, str]:
    """pid -> name of every live (not zombie) process whose environment holds TAG=tag."""
    mark = f"{TAG}={tag}".encode()
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if mark not in (d / "environ").read_bytes().split(b"\0"):
                continue
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
            name = (d / "comm").read_text().strip()
        except OSError:  # gone, or not ours
            continue
        if state not in "ZX":
            found[int(d.name)] = name
    return found


def engines(tag: str) -> dict[int, str]:
    return {pid: name for pid, name in tagged(tag).items() if name.startswith(("calib-lmp", "orted"))}


def kill_while_cutting(args: list[str], tmp: Path, n_engines: int = 1, cwd: Path = ROOT) -> float:
    """Start `calib ARGS` (its own store), SIGKILL it once n_engines engines run, and return the seconds until none
    of its processes is left (failing if one is after GONE_WITHIN_S, or if an orted ran beside the engines)."""
    tag = uuid.uuid4().hex
    env = {**os.environ, TAG: tag, "CALIB_STORE": str(tmp / "store")}
    with open(tmp / "calib.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "calib.cli", *args], cwd=cwd, env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 300
        while True:
            names = list(engines(tag).values())
            if sum(n.startswith("calib-lmp") for n in names) >= n_engines:
                break
            assert proc.poll() is None, f"calib ended before its engines ran: {(tmp / 'calib.log').read_text()}"
            assert time.monotonic() < deadline, "no engine started within 300 s"
            time.sleep(0.1)
        time.sleep(1.0)  # into the cut
        running = engines(tag)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    t0 = time.monotonic()
    while (left := tagged(tag)) and time.monotonic() - t0 < GONE_WITHIN_S:
        time.sleep(0.05)
    gone_s = time.monotonic() - t0
    for pid in left:  # do not leave them to the next test
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"left {GONE_WITHIN_S:g} s after calib was killed: {left} (running then: {running})"
    assert "orted" not in running.values(), f"an Open MPI orted ran beside the engines: {running}"
    print(f"{' '.join(args[:1])}: {len(running)} engine processes gone {gone_s:.2f} s after SIGKILL")
    return gone_s


def test_an_engine_outlives_the_thread_that_asked_for_it():
    """A process started by engine.start from a thread that then ends keeps running (the death signal belongs to
    calib's forking thread, which lives as long as calib)."""
    got: list[subprocess.Popen] = []
    t = threading.Thread(target=lambda: got.append(engine.start(["sleep", "30"])))
    t.start()
    t.join()
    try:
        time.sleep(0.5)
        assert got[0].poll() is None
    finally:
        got[0].kill()
        got[0].wait()


def test_a_started_process_dies_with_its_parent_even_by_sigkill():
    """A parent asks for a child from a pool thread, is SIGKILLed, and the child is gone within GONE_WITHIN_S."""
    tag = uuid.uuid4().hex
    code = ("import threading, time\nfrom calib.model import engine\n"
            "t = threading.Thread(target=lambda: engine.start(['sleep', '60']))\nt.start(); t.join()\n"
            "print('started', flush=True)\ntime.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, TAG: tag},
                              stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None and parent.stdout.readline().strip() == "started"
        child = [pid for pid, name in tagged(tag).items() if name == "sleep"]
        assert len(child) == 1
    finally:
        parent.kill()
        parent.wait()
    t0 = time.monotonic()
    while tagged(tag) and time.monotonic() - t0 < GONE_WITHIN_S:
        time.sleep(0.02)
    assert not tagged(tag)


def test_a_process_whose_parent_is_gone_before_it_execs_exits(tmp_path):
    """die_with_parent in a child whose parent has already died: it exits at once instead of running orphaned."""
    code = ("import os, sys\nfrom calib.model import engine\n"
            "pid = os.fork()\n"
            "if pid == 0:\n    engine.die_with_parent(-1)\n    open(sys.argv[1], 'w').write('ran')\n    os._exit(0)\n"
            "os.waitpid(pid, 0)\n")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "ran")], cwd=ROOT, check=True)
    assert not (tmp_path / "ran").exists()


@pytest.mark.engine
def test_calib_run_killed_leaves_no_engine(exe, tmp_path):
    assert kill_while_cutting(["run", "campaigns/tiny.toml", "--set", "seed=3", "--out", str(tmp_path / "o")],
                              tmp_path) < GONE_WITHIN_S


@pytest.mark.engine
def test_a_campaign_with_two_jobs_killed_leaves_no_engine(exe, tmp_path):
    assert kill_while_cutting(["single-factor", "campaigns/tiny_campaign.toml", "--jobs", "2", "--quiet",
                               "--out", str(tmp_path / "o")], tmp_path, n_engines=2) < GONE_WITHIN_S


@pytest.mark.engine
def test_calib_loop_killed_leaves_no_engine(exe, tmp_path):
    """The loop on made-up measured data (three moisture conditions, synthetic curves: no engine needed to make
    them), killed during its baseline runs."""
    measured = make_specimens(tmp_path / "measured", [{"diameter_mm": 6.0, "moisture_pct": m} for m in (10.0, 17.0,
                                                                                                         30.0)],
                              lambda c: 0.4)
    assert kill_while_cutting(["loop", "campaigns/loop_tiny.toml", "--measured", str(measured), "--jobs", "1",
                               "--quiet", "--out", str(tmp_path / "o")], tmp_path) < GONE_WITHIN_S
