import os
import stat
import sys
from pathlib import Path

import pytest

from calib.errors import EngineError
from calib.model import engine

ROOT = Path(__file__).resolve().parents[1]

ENGINE_NAMES = ("calib-lmp", "liggghts", "lmp_auto")
"""Executables that are the engine: calib's build (calib-lmp-<hash>), Debian's LIGGGHTS (liggghts, lmp_auto)."""

_GUARD: dict[str, Path] = {}  # "log": where starts of the engine by a test not marked `engine` are written


def _is_engine(executable: object, args: object) -> str | None:
    """What an engine start looks like: its executable, or the compiler building calib-lmp."""
    argv = [str(a) for a in args] if isinstance(args, (list, tuple)) else [str(args)]
    names = [os.path.basename(str(executable or ""))] + [os.path.basename(a) for a in argv[:1]]
    if any(n.startswith(ENGINE_NAMES) for n in names):
        return " ".join(argv)
    if any(a.endswith("calib_lmp.cpp") for a in argv):
        return "engine build: " + " ".join(argv)
    return None


def _audit(event: str, args: tuple) -> None:
    """Starts of the engine from this process (any thread): recorded while a test not marked `engine` runs."""
    if event != "subprocess.Popen" or "log" not in _GUARD:
        return
    what = _is_engine(args[0], args[1])
    if what:
        with open(_GUARD["log"], "a") as f:
            f.write(what + "\n")


sys.addaudithook(_audit)

_STAND_IN = """#!/bin/sh
# The engine, as a test not marked `engine` sees it: the start is recorded and fails.
echo "$0 $*" >> "{log}"
echo "engine started by a test not marked engine" >&2
exit 97
"""


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Every test session gets its own run store (packings are shared: they are deterministic and slow)."""
    store = tmp_path_factory.mktemp("store")
    os.environ["CALIB_STORE"] = str(store)
    yield


def _stand_ins(config) -> tuple[Path, Path]:
    """A folder of stand-in engines (calib-lmp, liggghts) and the log they write to, made once per session."""
    if "bin" not in _GUARD:
        base = Path(config._tmp_path_factory.mktemp("engine-guard"))
        log = base / "starts.log"
        (base / "bin").mkdir()
        for name in ("calib-lmp", "liggghts", "lmp_auto"):
            exe = base / "bin" / name
            exe.write_text(_STAND_IN.format(log=log))
            exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
        _GUARD["bin"], _GUARD["path"] = base / "bin", log
    return _GUARD["bin"], _GUARD["path"]


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """A test not marked `engine` runs with stand-ins for the engine (CALIB_ENGINE, CALIB_LIGGGHTS and first on
    PATH, inherited by the processes it starts) and the audit hook on: starting the engine fails the test."""
    item._engine_env = None
    if item.get_closest_marker("engine"):
        return
    folder, log = _stand_ins(item.config)
    log.write_text("")
    saved = {k: os.environ.get(k) for k in ("CALIB_ENGINE", "CALIB_LIGGGHTS", "PATH")}
    os.environ["CALIB_ENGINE"] = str(folder / "calib-lmp")
    os.environ["CALIB_LIGGGHTS"] = str(folder / "liggghts")
    os.environ["PATH"] = f"{folder}{os.pathsep}{saved['PATH'] or ''}"
    item._engine_env = saved
    _GUARD["log"] = log


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item):
    saved = getattr(item, "_engine_env", None)
    if saved is None:
        return
    _GUARD.pop("log", None)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Fail a test not marked `engine` that started the engine (in setup, call or teardown), naming the start."""
    outcome = yield
    log = _GUARD.get("path")
    if getattr(item, "_engine_env", None) is None or log is None or not log.exists():
        return
    starts = [ln for ln in log.read_text().splitlines() if ln.strip()]
    if not starts:
        return
    log.write_text("")
    report = outcome.get_result()
    report.outcome = "failed"
    report.longrepr = (f"{item.nodeid} started the engine but is not marked engine "
                       f"(add @pytest.mark.engine, or pytestmark = pytest.mark.engine): {starts[0]}")


@pytest.fixture(scope="session")
def exe() -> str:
    """The calib-lmp engine (built on first use); engine tests are skipped where it cannot be built."""
    try:
        return str(engine.calib_lmp())
    except EngineError as exc:  # pragma: no cover - no LIGGGHTS on this machine
        pytest.skip(f"calib-lmp unavailable: {exc}")
