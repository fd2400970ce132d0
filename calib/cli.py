"""The calib command line: parse, call one library function, turn a CalibError into one clean line + exit code."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from .errors import CalibError
from .stages.options import QUIET, STORE

app = typer.Typer(add_completion=False, rich_markup_mode=None, no_args_is_help=True,
                  pretty_exceptions_enable=False,
                  help="Calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's bond).")

SPEC = typer.Argument(..., help="run-spec TOML, or a campaign TOML (its model sections are run)", exists=False)
SET = typer.Option(None, "--set", help="override a parameter: KEY=VALUE (repeatable)")


def _echo(msg: str) -> None:
    typer.echo(msg)


@app.command()
def run(spec: Path = SPEC, out: Path = typer.Option(..., "--out", help="output folder"),
        set_: Optional[List[str]] = SET, vtk: bool = typer.Option(False, "--vtk", help="also write VTK files"),
        store: Optional[Path] = STORE, quiet: bool = QUIET) -> None:
    """Run one straw-cutting simulation and write force.csv, breaks.csv, force.png, summary.json into OUT."""
    from .stages.run import load_with_overrides, run_spec, summary_line

    s = load_with_overrides(spec, set_)
    summary = run_spec(s, out, store=store, quiet=quiet, vtk=vtk or None)
    _echo(summary_line(summary))
    _echo(f"wrote {out}/summary.json, force.csv, breaks.csv, force.png")


@app.command("build-engine")
def build_engine(force: bool = typer.Option(False, "--force")) -> None:
    """Compile calib-lmp (the LIGGGHTS driver with calib's parallel-bond model)."""
    from . import engine

    _echo(str(engine.build(force=force)))


from .stages import verbs as _verbs  # noqa: E402  (workflow verbs: single-factor, steepest, ccd, verify, report)

_verbs.register(app)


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


def main() -> None:
    try:
        app(standalone_mode=False)
    except (Exception, KeyboardInterrupt) as exc:
        report = failure(exc)
        if report is None:
            raise
        typer.echo(report[0], err=True)
        sys.exit(report[1])


if __name__ == "__main__":
    main()
