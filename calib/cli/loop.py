"""``calib loop SPEC.toml --measured PATH --out DIR``: close the loop between measurements and the calibrated model
(parse, call calib.loop.run_loop, print its summary lines)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import List, Optional

import typer

from .options import JOBS, QUIET, SCHED, STORE, campaign_jobs, check_jobs


def _parse_maps(items: list[str] | None) -> dict[str, str]:
    from ..errors import SpecError

    out = {}
    for item in items or []:
        if "=" not in item:
            raise SpecError(f"--map {item!r}: expected COVARIATE=SPEC_KEY, e.g. --map blade_speed_mm_min=speed_m_s")
        cov, key = (s.strip() for s in item.split("=", 1))
        out[cov] = key
    return out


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
    from ..errors import SpecError
    from ..loop.residuals import CovariateMap

    check_jobs(jobs)
    camp, cfg = loopmod.load(spec)
    if map_:
        current = {c: {"key": k, "factor": f} for c, (k, f) in cfg.covariates.mapping.items()}
        merged = CovariateMap.from_mapping({**current, **_parse_maps(map_)}, where="--map")
        cfg = dataclasses.replace(cfg, covariates=merged)
    if feature:
        from ..loop.measured import FEATURES

        if feature not in FEATURES:
            raise SpecError(f"--feature must be one of {', '.join(FEATURES)}, got {feature!r}")
        cfg = dataclasses.replace(cfg, feature=feature)
    res = loopmod.run_loop(camp, measured, out, cfg, n_jobs=campaign_jobs(camp, jobs),
                           store=store, quiet=quiet, scheduler=scheduler)
    for line in res.summary_lines():
        typer.echo(line)
    typer.echo(f"-> {Path(out) / 'loop' / 'loop.json'}")


def register(app: typer.Typer) -> None:
    """Add ``loop`` to ``app``."""
    app.command("loop")(loop)
