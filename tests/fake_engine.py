"""A stand-in for the LIGGGHTS engine, so the runner's tests exercise every failure path in milliseconds.

As a script (``python fake_engine.py``, cwd = run folder) it reads ``params.json``, appends
``start <tag> <pid>`` / ``end <tag>`` to an invocation log, sleeps, and behaves as ``mode`` says:
ok | crash | signal | hang | spawn_child | error_line | garbage | nan | inf | flaky (fails the first
time, while the file ``flag`` does not exist yet).
As a module it provides the matching parser ``parse`` and the job factory ``make_job``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

ENGINE = str(Path(__file__).resolve())
PARSER = "tests.fake_engine:parse"


def _note(params: dict, text: str) -> None:
    """Append one line to the invocation log in a single write (atomic with O_APPEND)."""
    log = params.get("invocations")
    if log:
        fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, (text + "\n").encode())
        finally:
            os.close(fd)


def main() -> int:
    params = json.loads(Path("params.json").read_text())
    tag, mode = params.get("tag", "?"), params.get("mode", "ok")
    _note(params, f"start {tag} {os.getpid()}")
    print(f"fake engine {tag} mode={mode}", flush=True)
    if mode == "spawn_child":
        import subprocess

        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
        Path("child.pid").write_text(str(child.pid))
        mode = "hang"
    if mode == "hang":
        time.sleep(3600)
    time.sleep(float(params.get("sleep", 0.0)))
    if mode == "flaky" and not Path(params["flag"]).exists():
        Path(params["flag"]).write_text("failed once")
        print("first attempt fails", flush=True)
        return 1
    if mode == "crash":
        print("Segmentation fault (simulated)", file=sys.stderr, flush=True)
        return 3
    if mode == "signal":
        import signal

        os.kill(os.getpid(), signal.SIGKILL)
    if mode == "error_line":
        print("ERROR: Lost atoms: original 100 current 99 (fix_wall.cpp:42)")
        print("Total wall time: 0:00:01")
        return 0
    out = {"f_max_N": params.get("f", 1.5), "cut_complete": True, "steps": 1000}
    if mode == "nan":
        out["f_max_N"] = float("nan")
    elif mode == "inf":
        out["f_max_N"] = float("inf")
    text = "}{ this is not json" if mode == "garbage" else json.dumps(out)
    Path("out.json").write_text(text)
    print("Total wall time: 0:00:00", flush=True)
    _note(params, f"end {tag}")
    return 0


def parse(run_dir: Path) -> dict:
    """Parser for the fake engine's out.json; EngineError when it is missing or not JSON."""
    from calib.errors import EngineError

    path = Path(run_dir) / "out.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise EngineError("out.json missing: the engine wrote no result") from None
    except ValueError as exc:
        raise EngineError(f"out.json is not valid JSON ({exc})") from None


def parse_crash(run_dir: Path) -> dict:
    """A buggy parser: raises something other than EngineError."""
    return {"f_max_N": 1 / 0}


def make_job(tag: str, invocations: Path | str | None = None, mode: str = "ok", sleep: float = 0.0,
             f: float = 1.5, stage: str = "run", label: dict | None = None, seed: int = 1,
             timeout_s: float = 30.0, engine_id: str = "fake-1", parser: str = PARSER,
             flag: Path | str | None = None):
    """A Job for the fake engine; same arguments give the same key (label and stage excepted)."""
    from calib.run import Job

    params = {"tag": tag, "mode": mode, "sleep": sleep, "f": f,
              "invocations": str(invocations) if invocations else None, "flag": str(flag) if flag else None}
    return Job(stage=stage, label=label if label is not None else {"tag": tag}, seed=seed,
               files={"params.json": json.dumps(params, sort_keys=True)},
               argv=(sys.executable, ENGINE), parser=parser, engine_id=engine_id, timeout_s=timeout_s)


def invocations(path: Path | str) -> list[list[str]]:
    """The invocation log as split lines ([] if no engine ever started)."""
    try:
        return [line.split() for line in Path(path).read_text().splitlines() if line.strip()]
    except FileNotFoundError:
        return []


if __name__ == "__main__":
    sys.exit(main())
