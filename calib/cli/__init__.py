"""The calib command line: the app, one module per verb family (parse, call one library function, print), and
``main``, which turns a CalibError into one clean line + exit code."""
from __future__ import annotations

import sys
from typing import Callable

import typer

from ..errors import CalibError
from . import calibrate, loop, run, stages

app = typer.Typer(add_completion=False, rich_markup_mode=None, no_args_is_help=True,
                  pretty_exceptions_enable=False,
                  help="Calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's bond).")

for _family in (run, calibrate, loop, stages):  # this order is the order of calib --help
    _family.register(app)


def failure(exc: BaseException) -> tuple[str, int] | None:
    """The one line and exit code the command line gives for ``exc``; None for a bug (it keeps its traceback)."""
    if isinstance(exc, CalibError):
        return f"error: {exc}", exc.exit_code
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted: finished runs are kept; run the same command again to resume", 130
    message = getattr(exc, "format_message", None)  # usage errors of typer's click: bad option, missing argument
    if isinstance(exc, Exception) and callable(message):
        return f"error: {message()} (see calib --help)", getattr(exc, "exit_code", 2) or 2
    return None


def script_main(fn: Callable[[], int | None]) -> int:
    """A bench script's entry point: ``fn()``'s exit code, or the one line and code of ``failure`` for a user error
    (a bug keeps its traceback)."""
    try:
        return int(fn() or 0)
    except (Exception, KeyboardInterrupt) as exc:
        report = failure(exc)
        if report is None:
            raise
        print(report[0], file=sys.stderr)
        return report[1]


def main() -> None:
    try:
        app(standalone_mode=False)
    except (Exception, KeyboardInterrupt) as exc:
        report = failure(exc)
        if report is None:
            raise
        typer.echo(report[0], err=True)
        sys.exit(report[1])
