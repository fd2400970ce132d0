"""A Job: one engine run, described completely enough to be content-addressed.

The key hashes everything that can change the engine's output (input files, arguments, engine build,
seed, parser) and nothing that cannot (where the engine binary lives, which stage asked for the run,
how the run is labelled), so identical runs are shared across stages and campaigns.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
from dataclasses import dataclass, replace
from pathlib import PurePosixPath, PureWindowsPath
from typing import Any, Callable, Mapping

from calib.errors import SpecError

KEY_SCHEMA = "calib.run.job/1"
"""The key recipe's version (a name, not a module path): bumped whenever the recipe changes, so old run folders are
never mistaken for new ones."""

ENGINE = "calib-lmp"
"""argv[0] and engine_id of a job for calib's own engine build, rendered without the engine
(calib.model.simulate.build_job): the runner puts the build's path and id in when the job runs (`Job.with_engine`,
calib.run.run_jobs), so the key is the key of the job with the build in it."""

MODEL = "calib.model."
"""Package of calib's model modules; their parsers are keyed by their path before this package (`_parser_key`)."""

RESERVED_FILES = frozenset({"log.txt", "summary.json", "failed.json", ".calib-owner.json"})
"""Names the runner writes itself in a run folder; a job may not supply them."""


@dataclass(frozen=True)
class Job:
    """One engine run: the files to write, the command to start, and how to read its output."""

    stage: str
    label: Mapping[str, Any]
    seed: int
    files: Mapping[str, str]
    argv: tuple[str, ...]
    parser: str
    engine_id: str
    timeout_s: float = 3600.0

    def __post_init__(self) -> None:
        # Plain containers: picklable for dask workers, and immune to later edits of the caller's dicts.
        object.__setattr__(self, "label", dict(self.label))
        object.__setattr__(self, "files", dict(self.files))
        object.__setattr__(self, "argv", tuple(str(a) for a in self.argv))
        _validate(self)

    def __hash__(self) -> int:
        return hash(self._hash())

    def _hash(self) -> str:
        key = self.__dict__.get("_key")
        if key is None:
            key = job_key(self.files, self.argv[1:], self.engine_id, self.seed, self.parser)
            object.__setattr__(self, "_key", key)
        return key

    @property
    def needs_engine(self) -> bool:
        """True for a job rendered for calib's engine build (`ENGINE`) that has not been given it yet."""
        return self.engine_id == ENGINE

    def with_engine(self, exe: str, engine_id: str) -> "Job":
        """This job with the engine executable ``exe`` (argv[0]) and its build id ``engine_id``."""
        return replace(self, argv=(str(exe), *self.argv[1:]), engine_id=engine_id)

    @property
    def key(self) -> str:
        """sha256 of what determines the result (see module docstring); cached after the first call. A job still
        waiting for its engine (`needs_engine`) has no key yet: the engine build is part of it."""
        if self.needs_engine:
            raise RuntimeError(f"job ({self.stage}) has no engine yet: give it one with Job.with_engine "
                               f"(calib.run.run_jobs does)")
        return self._hash()


def job_key(files: Mapping[str, str], args: tuple[str, ...], engine_id: str, seed: int, parser: str) -> str:
    """Content hash of a run; pure, so the engine side can compute it without building a Job."""
    payload = {
        "schema": KEY_SCHEMA,
        "files": sorted([name, text] for name, text in files.items()),
        "args": list(args),
        "engine_id": engine_id,
        "seed": int(seed),
        "parser": _parser_key(parser),
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def _parser_key(parser: str) -> str:
    """The parser as keys name it: a parser of calib's model by the module path it had before calib/model/ held
    the model (calib.model.simulate:parse_run as calib.simulate:parse_run), so runs stored then are still found."""
    return "calib." + parser.removeprefix(MODEL) if parser.startswith(MODEL) else parser


def _validate(job: Job) -> None:
    """Reject jobs the runner could not run or store faithfully, naming the field and the fix."""
    if not isinstance(job.stage, str) or not job.stage:
        raise SpecError(f"job stage must be a non-empty string, got {job.stage!r}")
    if isinstance(job.seed, bool) or not isinstance(job.seed, int):
        raise SpecError(f"job seed must be an integer, got {job.seed!r} ({job.stage})")
    if not job.argv or not job.argv[0]:
        raise SpecError(f"job argv is empty ({job.stage}); argv[0] must be the engine executable")
    if not isinstance(job.parser, str) or job.parser.count(":") != 1 or not all(job.parser.split(":")):
        raise SpecError(f"job parser must be 'module:function', got {job.parser!r}")
    if not isinstance(job.engine_id, str) or not job.engine_id:
        raise SpecError(f"job engine_id must be a non-empty string, got {job.engine_id!r}")
    try:
        timeout = float(job.timeout_s)
    except (TypeError, ValueError):
        timeout = math.nan
    if not timeout > 0 or not math.isfinite(timeout):
        raise SpecError(f"job timeout_s must be a positive number of seconds, got {job.timeout_s!r}")
    for name, text in job.files.items():
        _check_file_name(name)
        if not isinstance(text, str):
            raise SpecError(f"job file {name!r} must be text (str), got {type(text).__name__}")
    try:
        json.dumps(job.label, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"job label must be JSON-serialisable ({job.stage}): {exc}") from None
    if not all(isinstance(k, str) for k in job.label):
        raise SpecError(f"job label keys must be strings, got {list(job.label)!r}")


def _check_file_name(name: object) -> None:
    """A job file name must stay inside the run folder and not clash with the runner's own files."""
    if not isinstance(name, str) or not name:
        raise SpecError(f"job file names must be non-empty strings, got {name!r}")
    posix, windows = PurePosixPath(name), PureWindowsPath(name)
    if posix.is_absolute() or windows.is_absolute() or windows.drive or ".." in posix.parts or "\\" in name:
        raise SpecError(f"job file name {name!r} must be a relative path inside the run folder")
    if name in RESERVED_FILES:
        raise SpecError(f"job file name {name!r} is reserved by the runner; rename it")


def load_parser(spec: str) -> Callable[..., Mapping[str, Any]]:
    """Import the parser named 'module:function'; SpecError if it cannot be found."""
    module_name, _, func_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise SpecError(f"parser {spec!r}: cannot import module {module_name!r} ({exc})") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise SpecError(f"parser {spec!r}: module {module_name!r} has no function {func_name!r}")
    return func
