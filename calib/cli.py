"""The calib command line: parse, call one library function, turn a CalibError into one clean line + exit code."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from .errors import CalibError

app = typer.Typer(add_completion=False, rich_markup_mode=None, no_args_is_help=True,
                  pretty_exceptions_enable=False,
                  help="Calibrate bonded-particle DEM models of crop straw being cut (LIGGGHTS + calib's bond).")

SPEC = typer.Argument(..., help="spec / campaign TOML file", exists=False)
SET = typer.Option(None, "--set", help="override a parameter: KEY=VALUE (repeatable)")
STORE = typer.Option(None, "--store", help="run store folder (default $CALIB_STORE or ~/.cache/calib/store)")
QUIET = typer.Option(False, "--quiet", help="no progress bar: one log line per finished run")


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


def main() -> None:
    try:
        app(standalone_mode=False)
    except CalibError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        typer.echo("interrupted: finished runs are kept; run the same command again to resume", err=True)
        sys.exit(130)
    except Exception as exc:  # usage errors of typer's click: bad option, missing argument, unknown command
        message = getattr(exc, "format_message", None)
        if not callable(message):
            raise
        typer.echo(f"error: {message()} (see calib --help)", err=True)
        sys.exit(getattr(exc, "exit_code", 2) or 2)


if __name__ == "__main__":
    main()
