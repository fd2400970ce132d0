"""The calibration figure: the GP against one factor, or its mean over two factors with the consistent set."""
from __future__ import annotations

import numpy as np

from ..design.factors import coded_to_actual
from .base import RESPONSE
from .consistent import consistent_mask, z_value


def plot(res, ax) -> None:
    """GP mean contours, the target band, the consistent set, the evaluated points and the chosen point."""
    t = res.runs
    ok = t[t["status"] != "failed"] if len(t) else t
    bad = t[t["status"] == "failed"] if len(t) else t
    if len(res.factors) == 1:
        _plot_1d(res, ax, ok)
        return
    XA, XB, M, cons = _slice(res)
    _surface(res, ax, XA, XB, M, cons)
    sc = _points(res, ax, ok, bad)
    _axes(res, ax)
    try:
        ax.figure.colorbar(sc, ax=ax, label="batch")
    except Exception:
        pass
    ax.legend(fontsize=7, loc="best")


def _plot_1d(res, ax, ok) -> None:
    sur, f = res.surrogate, res.factors[0]
    lo, hi = res.target * (1 - res.tol), res.target * (1 + res.tol)
    xc = np.linspace(-1, 1, 301)
    mu, sd = sur.predict(xc[:, None])
    xa = coded_to_actual(xc, f)
    m = sur.untransform(mu)
    z = z_value(res.confidence)
    ax.fill_between(xa, sur.untransform(mu - z * sd), sur.untransform(mu + z * sd), color="C0", alpha=0.25,
                    label=f"GP {100 * res.confidence:g}% band")
    ax.plot(xa, m, "C0-", label="GP mean")
    ax.axhspan(lo, hi, color="C2", alpha=0.3, label=f"target ±{100 * res.tol:g}%")
    ax.scatter(ok[f.name], ok[RESPONSE], c=ok["batch"], cmap="viridis", edgecolor="k", zorder=3, label="runs")
    ax.plot([res.chosen_actual[f.name]], [res.predicted_f_max_N], "r*", ms=16, zorder=4, label="chosen")
    ax.set_xlabel(f.name)
    ax.set_ylabel("F_max (N)")
    if f.is_log:
        ax.set_xscale("log")
    ax.legend(fontsize=7)


def _slice(res):
    """The first two factors on a grid (the others at the chosen point): actual axes, GP mean, consistent mask."""
    sur, facs = res.surrogate, res.factors
    g = np.linspace(-1, 1, 121)
    A, B = np.meshgrid(g, g)
    Xc = np.tile(np.array([res.chosen_coded[f.name] for f in facs]), (A.size, 1))
    Xc[:, 0], Xc[:, 1] = A.ravel(), B.ravel()
    mu, _ = sur.predict(Xc)
    M = sur.untransform(mu).reshape(A.shape)
    cons = consistent_mask(sur, Xc, res.target, res.confidence, res.measured_sd).reshape(A.shape)
    return coded_to_actual(A, facs[0]), coded_to_actual(B, facs[1]), M, cons


def _surface(res, ax, XA, XB, M, cons) -> None:
    """Contours of the GP mean, the consistent set (blue) and the target band (green)."""
    lo, hi = res.target * (1 - res.tol), res.target * (1 + res.tol)
    pos = M[np.isfinite(M) & (M > 0)]
    if len(pos) and pos.max() > pos.min():
        levels = (np.geomspace(pos.min(), pos.max(), 12) if res.log_response
                  else np.linspace(float(np.nanmin(M)), float(np.nanmax(M)), 12))[1:-1]
        cs = ax.contour(XA, XB, M, levels=levels, colors="0.45", linewidths=0.7)
        ax.clabel(cs, fontsize=6, fmt="%.3g")
    ax.contourf(XA, XB, cons.astype(float), levels=[0.5, 1.5], colors=["C0"], alpha=0.18)
    ax.contour(XA, XB, cons.astype(float), levels=[0.5], colors=["C0"], linestyles="--", linewidths=1)
    if M.min() < hi and M.max() > lo:
        ax.contourf(XA, XB, M, levels=[lo, hi], colors=["C2"], alpha=0.55)
    if M.min() < res.target < M.max():
        ax.contour(XA, XB, M, levels=[res.target], colors=["C2"], linewidths=1.5)


def _points(res, ax, ok, bad):
    """The runs coloured by batch, failed runs as crosses, the chosen point as a star; returns the runs' scatter."""
    fa, fb = res.factors[0], res.factors[1]
    sc = ax.scatter(ok[fa.name], ok[fb.name], c=ok["batch"], cmap="viridis", edgecolor="k", s=28, zorder=3,
                    clip_on=False)
    if len(bad):
        ax.scatter(bad[fa.name], bad[fb.name], marker="x", c="r", s=30, zorder=3, label="failed")
    ax.plot([res.chosen_actual[fa.name]], [res.chosen_actual[fb.name]], "r*", ms=16, mec="k", zorder=4,
            label="chosen", clip_on=False)
    return sc


def _axes(res, ax) -> None:
    """Log or linear axes padded 3 % beyond each factor's range, labels and the title."""
    fa, fb = res.factors[0], res.factors[1]
    for f, setscale, setlim in ((fa, ax.set_xscale, ax.set_xlim), (fb, ax.set_yscale, ax.set_ylim)):
        if f.is_log:
            setscale("log")
            setlim(f.low / (f.high / f.low) ** 0.03, f.high * (f.high / f.low) ** 0.03)
        else:
            pad = 0.03 * (f.high - f.low)
            setlim(f.low - pad, f.high + pad)
    ax.set_xlabel(fa.name)
    ax.set_ylabel(fb.name)
    title = (f"F_max GP mean (N); green: target {res.target:g} N ±{100 * res.tol:g}%;\n"
             f"blue dashed: consistent set; dots: runs by batch ({res.runs_used} runs, {res.stopped_because})")
    if len(res.factors) > 2:
        title += "\nslice through the chosen point"
    ax.set_title(title, fontsize=8)
