"""``calib run`` (one simulation) and ``calib build-engine`` (the engine it needs)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from .options import QUIET, STORE, execution

SPEC = typer.Argument(..., help="run-spec TOML, or a campaign TOML (its model sections are run)", exists=False)
SET = typer.Option(None, "--set", help="override a parameter: KEY=VALUE (repeatable)")


def run(spec: Path = SPEC, out: Path = typer.Option(..., "--out", help="output folder"),
        set_: Optional[List[str]] = SET, vtk: bool = typer.Option(False, "--vtk", help="also write VTK files"),
        store: Optional[Path] = STORE, quiet: bool = QUIET) -> None:
    """Run one straw-cutting simulation and write force.csv, breaks.csv, force.png, summary.json into OUT."""
    from ..stages.run import load_with_overrides, run_spec, summary_line

    s = load_with_overrides(spec, set_)
    summary = run_spec(s, out, execution(None, 1, store, quiet), vtk=vtk or None)
    typer.echo(summary_line(summary))
    typer.echo(f"wrote {out}/summary.json, force.csv, breaks.csv, force.png")


def build_engine(force: bool = typer.Option(False, "--force")) -> None:
    """Compile calib-lmp (the LIGGGHTS driver with calib's parallel-bond model)."""
    from ..model import engine

    typer.echo(str(engine.build(force=force)))


def register(app: typer.Typer) -> None:
    """Add ``run`` and ``build-engine`` to ``app``."""
    app.command("run")(run)
    app.command("build-engine")(build_engine)
