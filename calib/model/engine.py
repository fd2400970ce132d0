"""The engine: Debian's LIGGGHTS 3.8 plus calib-lmp, calib's own driver carrying the parallel-bond model.

calib-lmp is built from engine/calib_lmp.cpp against libliggghts (``make engine`` or `build()`); its id (hash of the
binary and the LIGGGHTS package version) enters every run's cache key.
"""
from __future__ import annotations

import functools
import hashlib
import os
import queue
import shutil
import signal
import subprocess
import tempfile
import threading
from concurrent.futures import Future
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from ..errors import EngineError

ROOT = Path(__file__).resolve().parents[2]
SOURCE = ROOT / "engine" / "calib_lmp.cpp"
BUILD_DIR = ROOT / "engine" / "build"
MPI_INC = "/usr/lib/x86_64-linux-gnu/openmpi/include"
MPI_LIB = "/usr/lib/x86_64-linux-gnu/openmpi/lib"
CXXFLAGS = ["-O3", "-march=native", "-fno-math-errno", "-ffp-contract=off", "-std=c++14", "-DOMPI_SKIP_MPICXX", "-DLAMMPS_SMALLBIG"]
INSTALL_HINT = "install it with: make setup (apt-get install liggghts libliggghts-dev libopenmpi-dev g++)"


def liggghts_exe() -> Path:
    """The stock LIGGGHTS executable (used for packing, which needs no bonds)."""
    exe = os.environ.get("CALIB_LIGGGHTS") or shutil.which("liggghts")
    if not exe or not Path(exe).exists():
        raise EngineError(f"LIGGGHTS not found (no 'liggghts' on PATH, CALIB_LIGGGHTS unset): {INSTALL_HINT}")
    return Path(exe)


SINGLETON_MPI = {"OMPI_MCA_ess_singleton_isolated": "1", "OMPI_MCA_pml": "ob1", "OMPI_MCA_btl": "self"}
"""Open MPI settings for a one-process engine: no orted, no network transports probed (private_mpi_session)."""


@contextmanager
def private_mpi_session() -> Iterator[dict[str, str]]:
    """The environment for one engine process, with an Open MPI session directory of its own.

    Every LIGGGHTS process is an MPI singleton; by default they all create /tmp/ompi.<host>.<uid>, and Open MPI 4
    fails MPI_Init ("A call to mkdir was unable to create the desired directory ... File exists") when two create it
    at the same moment (open-mpi/ompi#8510). A private orte_tmpdir_base removes the shared directory.

    The engines never talk to another rank, so the singleton starts isolated (no orted helper) with only the
    in-process transport (SINGLETON_MPI): an engine then starts in about 0.08 s instead of 0.42 s, a fifth
    of the implicit scheme's 5 mm tiny cut (`make bench-start`). A value the caller's environment sets is kept."""
    with tempfile.TemporaryDirectory(prefix="calib-mpi-") as d:
        yield {**SINGLETON_MPI, **os.environ, "OMPI_MCA_orte_tmpdir_base": d}


PR_SET_PDEATHSIG = 1


@functools.lru_cache(maxsize=1)
def _prctl() -> Callable[..., int] | None:
    """libc's prctl (Linux), resolved in the parent: a forked child only calls it."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl  # type: ignore[no-any-return]
    except (OSError, AttributeError):
        return None


def die_with_parent(parent: int) -> None:
    """In a child (before exec, or as a process pool's initializer): have the kernel SIGKILL it when its parent dies,
    even by SIGKILL (PR_SET_PDEATHSIG), and exit at once if the parent `parent` is already gone. Not Linux: nothing
    (the run's timeout still bounds an orphan)."""
    prctl = _prctl()
    if prctl is not None:
        prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


class _Forker:
    """The one thread that forks every engine process. PR_SET_PDEATHSIG fires when the *thread* that forked the
    child ends, not its process, so an engine forked by a pool thread would be killed when that thread ends; this
    daemon thread ends only with the process (and is started again in a forked child of it)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pid: int | None = None
        self._queue: queue.SimpleQueue[tuple[Callable[[], Any], Future[Any]]] = queue.SimpleQueue()

    def submit(self, fn: Callable[[], Any]) -> Future[Any]:
        with self._lock:
            if self._pid != os.getpid():
                self._queue = queue.SimpleQueue()
                threading.Thread(target=self._serve, args=(self._queue,), name="calib-engine-forker",
                                 daemon=True).start()
                self._pid = os.getpid()
            fut: Future[Any] = Future()
            self._queue.put((fn, fut))
        return fut

    @staticmethod
    def _serve(jobs: queue.SimpleQueue[tuple[Callable[[], Any], Future[Any]]]) -> None:
        while True:
            fn, fut = jobs.get()
            try:
                fut.set_result(fn())
            except BaseException as exc:  # handed to the caller
                fut.set_exception(exc)


_FORKER = _Forker()


def _kill_unclaimed(fut: Future[subprocess.Popen[Any]]) -> None:
    if fut.exception() is None:
        proc = fut.result()
        proc.kill()
        proc.wait()


def start(argv: Sequence[str], **popen: Any) -> subprocess.Popen[Any]:
    """subprocess.Popen(argv, **popen) for an engine that the kernel SIGKILLs when this process dies, by any
    signal, from whichever thread it is called (see _Forker). Under private_mpi_session it has no Open MPI helper
    (orted); one that another environment starts exits when its parent's pipe closes."""
    _prctl()
    fut = _FORKER.submit(functools.partial(subprocess.Popen, list(argv), preexec_fn=functools.partial(
        die_with_parent, os.getpid()), **popen))
    try:
        return fut.result()
    except BaseException:
        fut.add_done_callback(_kill_unclaimed)  # interrupted while it started: not left running unclaimed
        raise


def run(argv: Sequence[str], timeout: float | None = None, **popen: Any) -> int:
    """Run an engine (see `start`) to its end and return its exit code; on a timeout (subprocess.TimeoutExpired)
    or any error it is killed first."""
    proc = start(argv, **popen)
    try:
        return proc.wait(timeout)
    except BaseException:
        proc.kill()
        proc.wait()
        raise


def _source_hash(extra_flags: tuple[str, ...] = (), source: Path = SOURCE) -> str:
    return hashlib.sha256(source.read_bytes() + " ".join([*CXXFLAGS, *extra_flags]).encode()).hexdigest()[:16]


def build(force: bool = False, extra_flags: tuple[str, ...] = (), source: Path | None = None) -> Path:
    """Compile calib-lmp (about 1.5 s) unless an up-to-date binary exists; return its path.

    `extra_flags` (e.g. ``("-mno-avx512f",)``) builds a variant beside the default one, without touching the
    `calib-lmp` link: the tests use it to run the bond kernel's AVX2 and scalar code paths too. `source` builds
    another version of engine/calib_lmp.cpp the same way, beside it (bench/bench_engine.py --vs-rev)."""
    variant = bool(extra_flags) or source is not None
    source = SOURCE if source is None else Path(source)
    if not source.exists():
        raise EngineError(f"{source}: bond model source missing; reinstall calib from its repository")
    out = BUILD_DIR / f"calib-lmp-{_source_hash(tuple(extra_flags), source)}"
    link = BUILD_DIR / "calib-lmp"
    if out.exists() and not force:
        if not variant and (not link.exists() or link.resolve() != out.resolve()):
            link.unlink(missing_ok=True)
            link.symlink_to(out.name)
        return out
    if not Path("/usr/include/liggghts/lammps.h").exists():
        raise EngineError(f"LIGGGHTS headers not found (/usr/include/liggghts): {INSTALL_HINT}")
    cxx = shutil.which("g++")
    if not cxx:
        raise EngineError(f"g++ not found: {INSTALL_HINT}")
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".tmp{os.getpid()}")
    cmd = [cxx, *CXXFLAGS, *extra_flags, "-I/usr/include/liggghts", f"-I{MPI_INC}", str(source), "-o", str(tmp),
           f"-L{MPI_LIB}", "-lliggghts", "-lmpi"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tmp.unlink(missing_ok=True)
        errs = [ln for ln in res.stderr.splitlines() if "error" in ln] or res.stderr.strip().splitlines() or ["?"]
        last = errs[0]
        raise EngineError(f"building calib-lmp failed: {last} ({INSTALL_HINT})")
    os.replace(tmp, out)
    if not variant:
        link.unlink(missing_ok=True)
        link.symlink_to(out.name)
    return out


def calib_lmp() -> Path:
    """Path of the calib-lmp driver: $CALIB_ENGINE, else the build (compiled on first use)."""
    env = os.environ.get("CALIB_ENGINE")
    if env:
        if not Path(env).exists():
            raise EngineError(f"CALIB_ENGINE={env} does not exist: unset it or point it at a calib-lmp binary")
        return Path(env)
    liggghts_exe()
    return build()


@functools.lru_cache(maxsize=None)
def liggghts_version() -> str:
    """The Debian package version of LIGGGHTS (e.g. 3.8.0+repack1-9), or 'unknown'."""
    try:
        res = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"], capture_output=True, text=True)
        return res.stdout.strip() or "unknown"
    except OSError:
        return "unknown"


@functools.lru_cache(maxsize=None)
def _file_hash(path: str, mtime: float) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def engine_id(exe: Path | None = None) -> str:
    """Identity of the engine build: calib-lmp binary hash + LIGGGHTS version."""
    exe = Path(exe or calib_lmp()).resolve()
    return f"calib-lmp-{_file_hash(str(exe), exe.stat().st_mtime)}+liggghts-{liggghts_version()}"


def versions(exe: Path | None = None) -> dict[str, str]:
    """Versions for manifests; `exe` is the binary a run used (default: the current build)."""
    from .. import __version__

    return {"calib": __version__, "liggghts": liggghts_version(), "calib_lmp": engine_id(exe)}


if __name__ == "__main__":  # python -m calib.model.engine  -> build
    print(build())
