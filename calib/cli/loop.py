"""``calib loop SPEC.toml --measured PATH --out DIR``: close the loop between measurements and the calibrated model
(parse, call calib.loop.run_loop, print its summary lines)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from .options import JOBS, QUIET, SCHED, STORE, check_jobs, execution


def loop(spec: Path = typer.Argument(..., help="campaign TOML (with an optional [loop] section)"),
         measured: Optional[Path] = typer.Option(None, "--measured",
                                                 help="folder (specimens.csv + one curve CSV per specimen) "
                                                      "or a summary CSV; default [loop].measured"),
         out: Path = typer.Option(..., "--out", help="output folder: writes OUT/loop/"),
         map_: Optional[List[str]] = typer.Option(None, "--map",
                                                  help="map a covariate to a spec key: COVARIATE=KEY "
                                                       "(repeatable; KEY empty removes a default)"),
         feature: Optional[str] = typer.Option(None, "--feature", help="feature to attribute (default F_max)"),
         jobs: int = JOBS, store: Optional[Path] = STORE, quiet: bool = QUIET,
         scheduler: Optional[str] = SCHED) -> None:
    """Residuals at every measured condition, their structure, attribution to an effect by simulation,
    the effect re-calibrated: OUT/loop/loop.json, manifest.json and figures."""
    from .. import loop as loopmod

    check_jobs(jobs)
    camp, cfg = loopmod.load(spec)
    cfg = cfg.with_cli(map_, feature)
    res = loopmod.run_loop(camp, measured, out, cfg, execution=execution(camp, jobs, store, quiet, scheduler))
    for line in res.summary_lines():
        typer.echo(line)
    typer.echo(f"-> {Path(out) / 'loop' / 'loop.json'}")


def register(app: typer.Typer) -> None:
    """Add ``loop`` to ``app``."""
    app.command("loop")(loop)
