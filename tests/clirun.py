"""calib's command line in-process (typer's CliRunner on calib.cli.app), reported as `calib` itself reports:
the exit code and, for a user error, the one `error: ...` line of calib.cli.main."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from typer.testing import CliRunner

from calib.cli import app, failure


@dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str

    @property
    def lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.strip()]


def calib(args: Sequence[object], env: Mapping[str, str] | None = None) -> Outcome:
    res = CliRunner().invoke(app, [str(a) for a in args], env=dict(env or {}), standalone_mode=False)
    exc = res.exception
    if exc is not None and not isinstance(exc, SystemExit):
        report = failure(exc)
        if report is None:  # a bug: the user would see a traceback
            raise exc
        return Outcome(report[1], res.stdout, res.stderr + report[0] + "\n")
    return Outcome(res.exit_code, res.stdout, res.stderr)


def check_clean_error(res: Outcome, out: Path | None, *words: str) -> str:
    """Non-zero exit, exactly one line on stderr containing every word, nothing (half-)written in OUT."""
    assert res.code != 0, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr + res.stdout
    assert len(res.lines) == 1, res.stderr
    for w in words:
        assert w in res.lines[0], (w, res.lines[0])
    if out is not None:
        assert not out.exists() or not any(out.rglob("*")), sorted(map(str, out.rglob("*")))
    return res.lines[0]
