"""The workflow stages: single-factor, steepest, ccd, verify, report (parse, call calib.stages, print). The workflow
and its dependencies (pandas, statsmodels, matplotlib) are imported when a stage runs, not for ``calib --help``."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from .options import JOBS, QUIET, SCHED, STORE, execution

OUT = typer.Option(..., "--out", help="campaign output folder (each stage writes OUT/<stage>/)")
RESULTS = typer.Option(None, "--results", help="analyse this stored results CSV instead of running the engine")
DROP = typer.Option(False, "--drop-bad-rows",
                    help="leave out rows of --results/--measured with an empty or non-numeric cell (listed as a "
                         "warning) instead of stopping")


def _camp(spec: Optional[Path]):
    from ..model.campaign import load

    return load(spec) if spec is not None else None


def _warn(warnings) -> None:
    for w in warnings or ():
        typer.echo(f"warning: {w}", err=True)


def single_factor(spec: Optional[Path] = typer.Argument(None), out: Path = OUT, results: Optional[Path] = RESULTS,
                  jobs: int = JOBS, store: Optional[Path] = STORE, quiet: bool = QUIET,
                  scheduler: Optional[str] = SCHED, drop_bad_rows: bool = DROP) -> None:
    """Screening: one factor at a time over log-spaced levels, replicate seeds, one-way ANOVA per factor."""
    from ..stages import workflow

    camp = _camp(spec)
    res = workflow.single_factor(camp, out, results=results, execution=execution(camp, jobs, store, quiet, scheduler),
                                 drop_bad_rows=drop_bad_rows)
    _warn(res.warnings)
    typer.echo(res.to_frame().to_string())
    typer.echo(f"significant: {', '.join(res.significant) or 'none'}  -> {out}/single_factor/")


def steepest(spec: Optional[Path] = typer.Argument(None), out: Path = OUT, results: Optional[Path] = RESULTS,
             target: Optional[float] = typer.Option(None, "--target", help="target F_max (N)"),
             jobs: int = JOBS, store: Optional[Path] = STORE, quiet: bool = QUIET,
             scheduler: Optional[str] = SCHED, drop_bad_rows: bool = DROP) -> None:
    """Steepest ascent on the significant factors: best step and the CCD levels."""
    from ..stages import workflow

    camp = _camp(spec)
    res = workflow.steepest(camp, out, results=results, target=target,
                            execution=execution(camp, jobs, store, quiet, scheduler), drop_bad_rows=drop_bad_rows)
    _warn(res.warnings)
    typer.echo(res.to_frame().to_string(index=False))
    typer.echo(f"best step {res.best_step}; CCD levels {res.ccd_levels}  -> {out}/steepest/")


def ccd(spec: Optional[Path] = typer.Argument(None), out: Path = OUT, results: Optional[Path] = RESULTS,
        optimize: bool = typer.Option(False, "--optimize", help="find the point where F_max = target"),
        target: Optional[float] = typer.Option(None, "--target", help="target F_max (N)"),
        factor_cols: Optional[List[str]] = typer.Option(None, "--factor-col",
                                                        help="coded factor columns of --results"),
        elimination: Optional[bool] = typer.Option(None, "--elimination/--no-elimination",
                                                   help="hierarchical backward elimination"),
        alpha_out: Optional[float] = typer.Option(
            None, "--alpha-out", help="elimination drops terms with p > this (default [ccd].alpha_out or 0.10, "
                                      "as Design-Expert)"),
        region: Optional[str] = typer.Option(
            None, "--region", help="optimisation region: cube (factorial ±1), sphere (rotatable, radius α) or "
                                   "axial (±α box); default the design's own (sphere for a rotatable CCD)"),
        jobs: int = JOBS, store: Optional[Path] = STORE, quiet: bool = QUIET,
        scheduler: Optional[str] = SCHED, drop_bad_rows: bool = DROP) -> None:
    """Rotatable central composite design, quadratic response surface, ANOVA, optimisation."""
    from ..stages import workflow

    camp = _camp(spec)
    res = workflow.ccd(camp, out, results=results, optimize=optimize, target=target,
                       factor_cols=tuple(factor_cols or ("A_coded", "B_coded")),
                       execution=execution(camp, jobs, store, quiet, scheduler), elimination=elimination,
                       drop_bad_rows=drop_bad_rows, alpha_out=alpha_out, region=region)
    _warn(res.warnings)
    for line in res.summary_lines():
        typer.echo(line)
    typer.echo(f"-> {out}/ccd/")


def verify(spec: Path = typer.Argument(...), out: Path = OUT,
           measured: Optional[Path] = typer.Option(None, "--measured", help="measured table CSV"),
           results: Optional[Path] = RESULTS, jobs: int = JOBS, store: Optional[Path] = STORE,
           quiet: bool = QUIET, scheduler: Optional[str] = SCHED, drop_bad_rows: bool = DROP) -> None:
    """The calibrated model at every measured condition: simulated vs measured (the paper's Table 8)."""
    from ..stages import workflow

    camp = _camp(spec)
    t = workflow.verify(camp, out, measured=measured, results=results,
                        execution=execution(camp, jobs, store, quiet, scheduler), drop_bad_rows=drop_bad_rows)
    _warn(t.attrs.get("warnings"))
    typer.echo(t.to_string(index=False))


def report(out: Path = typer.Argument(..., help="campaign output folder")) -> None:
    """One Markdown + HTML report of every stage found in OUT."""
    from ..stages.report import write_report

    md = write_report(out)
    typer.echo(f"wrote {md} and {md.with_suffix('.html')}")


def register(app: typer.Typer) -> None:
    """Add the workflow stages to ``app``, in the order of the workflow."""
    app.command("single-factor")(single_factor)
    app.command("steepest")(steepest)
    app.command("ccd")(ccd)
    app.command("verify")(verify)
    app.command("report")(report)
