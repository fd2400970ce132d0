"""Response-surface models: second-order polynomial fitted by OLS on coded factors.

Full quadratic in k coded factors (letters A, B, ... in the formula):
``y = b0 + Σ b_i x_i + Σ_{i<j} b_ij x_i x_j + Σ b_ii x_i^2``, fitted with a statsmodels formula such as
``y ~ A + B + A:B + I(A**2) + I(B**2)``.  Reported: coefficient table, sequential (Type I), Type II and Type III
(partial) ANOVA, R², adjusted R², predicted R² from PRESS (``PRESS = Σ (e_i / (1 - h_ii))^2``,
``pred R² = 1 - PRESS/SS_tot``, ``h_ii`` the leverages; not defined when a leverage is 1 to within 1e-4, as at
the single centre point of a rotatable CCD), the model F test, and lack of fit against pure error from replicated
settings (``F_lof = (SS_lof/df_lof) / (SS_pe/df_pe)``, ``SS_lof = SS_resid - SS_pe``).

Design-Expert's view of the same fit: one ANOVA table (:func:`anova_table`: Model, each term with its Type III
sum of squares, Residual, Lack of Fit, Pure Error, Cor Total), its fit statistics (:func:`fit_statistics`: std dev,
mean, C.V. %, PRESS, R², adjusted and predicted R², adequate precision), t-based 95 % confidence and prediction
intervals of the predicted response (``ŷ0 ± t(0.975, df_resid) s sqrt(x0'(X'X)^-1 x0 [+ 1])``) and an adequacy
check (:func:`adequacy`).

Terms are held as exponent tuples (``(1, 1)`` = AB, ``(2, 0)`` = A^2), so predictions and gradients are exact
polynomial evaluations and hierarchy (``A`` is contained in ``AB`` and ``A^2``) is a component-wise comparison.
"""

from __future__ import annotations

import itertools
import math
import re
import string
import warnings as _warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import pandas as pd

from calib.errors import SpecError, StatsError

Term = tuple[int, ...]

# 1 - h below this: the run's leverage is 1 up to the rounding of published coded values (1.414 for √2 leaves the
# single centre point of a rotatable 2-factor CCD at 1 - 1.8e-7; 1.41 at about 1 - 7e-5), so PRESS is not defined
LEVERAGE_ONE_TOL = 1e-4


def quadratic_terms(k: int) -> list[Term]:
    """Full quadratic terms (no intercept) in Design-Expert order: A, B, ..., AB, AC, ..., A^2, B^2, ..."""
    lin = [tuple(int(i == j) for i in range(k)) for j in range(k)]
    inter = [tuple(int(i in (a, b)) for i in range(k)) for a, b in itertools.combinations(range(k), 2)]
    sq = [tuple(2 * int(i == j) for i in range(k)) for j in range(k)]
    return lin + inter + sq


def term_label(term: Term, letters: Sequence[str]) -> str:
    """``(1, 0)`` -> ``A``; ``(1, 1)`` -> ``AB``; ``(2, 0)`` -> ``A^2``; ``(2, 1)`` -> ``A^2B``."""
    return "".join(L + (f"^{e}" if e > 1 else "") for L, e in zip(letters, term) if e > 0)


def term_formula(term: Term, letters: Sequence[str]) -> str:
    """Formula piece: ``A``, ``A:B`` for pure interactions, ``I(A**2)``/``I(A**2 * B)`` otherwise."""
    parts = [(L, e) for L, e in zip(letters, term) if e > 0]
    if all(e == 1 for _, e in parts):
        return ":".join(L for L, _ in parts)
    return "I(" + " * ".join(f"{L}**{e}" if e > 1 else L for L, e in parts) + ")"


def parse_term(label: str, k: int) -> Term:
    """Parse ``"A"``, ``"AB"``, ``"A:B"``, ``"A^2"``, ``"A^2B"`` / ``"A2B"`` into an exponent tuple over k factors."""
    s = re.sub(r"[\s:*]", "", str(label)).upper()
    letters = string.ascii_uppercase[:k]
    exps = [0] * k
    pos = 0
    for m in re.finditer(r"([A-Z])\^?(\d*)", s):
        if m.start() != pos or m.group(1) not in letters:
            raise SpecError(f"model term {label!r} is not understood; use letters {', '.join(letters)} "
                            "as in 'A', 'AB', 'A^2', 'A^2B'")
        exps[letters.index(m.group(1))] += int(m.group(2) or 1)
        pos = m.end()
    if pos != len(s) or sum(exps) == 0:
        raise SpecError(f"model term {label!r} is not understood; write terms like 'A', 'AB', 'A^2', 'A^2B'")
    return tuple(exps)


def _contains(big: Term, small: Term) -> bool:
    return big != small and all(b >= s for b, s in zip(big, small))


def _design_matrix(X: np.ndarray, terms: Sequence[Term]) -> np.ndarray:
    X = np.atleast_2d(np.asarray(X, dtype=float))
    cols = [np.ones(len(X))] + [np.prod(X ** np.asarray(t, dtype=float), axis=1) for t in terms]
    return np.column_stack(cols)


def _num(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class RSMResult:
    """A fitted response-surface model (see module doc for the equations)."""

    response: str
    factor_cols: tuple[str, ...]
    letters: tuple[str, ...]
    terms: tuple[Term, ...]
    params: np.ndarray                      # [intercept, *terms]
    formula: str
    table: pd.DataFrame                     # index term label; coef, std_err, t, p
    anova_type1: pd.DataFrame
    anova_type2: pd.DataFrame
    n_runs: int
    df_model: int
    df_resid: int
    ss_total: float
    ss_resid: float
    r2: float
    adj_r2: float
    press: float | None
    pred_r2: float | None
    model_F: float | None
    model_p: float | None
    lack_of_fit: dict[str, Any]             # ss_lof, df_lof, ss_pe, df_pe, F, p
    X: np.ndarray                           # coded factor settings of the runs (n, k)
    y: np.ndarray
    leverage: np.ndarray
    eliminated: tuple[dict, ...] = ()
    warnings: tuple[str, ...] = ()
    fit: Any = field(default=None, repr=False)  # the statsmodels RegressionResults
    anova_type3: pd.DataFrame = field(default_factory=pd.DataFrame)  # partial SS per term (+ Residual)

    @property
    def k(self) -> int:
        return len(self.factor_cols)

    @property
    def term_labels(self) -> list[str]:
        return [term_label(t, self.letters) for t in self.terms]

    @property
    def lack_of_fit_F(self) -> float | None:
        return self.lack_of_fit.get("F")

    @property
    def lack_of_fit_p(self) -> float | None:
        return self.lack_of_fit.get("p")

    @property
    def mse(self) -> float:
        """Residual mean square ``SS_resid / df_resid`` (σ² estimate)."""
        return self.ss_resid / self.df_resid

    @property
    def coefs(self) -> dict[str, float]:
        return dict(zip(["Intercept", *self.term_labels], map(float, self.params)))

    def _as_array(self, coded) -> np.ndarray:
        if isinstance(coded, pd.DataFrame):
            cols = []
            for c, L in zip(self.factor_cols, self.letters):
                if c in coded.columns:
                    cols.append(coded[c].to_numpy(dtype=float))
                elif L in coded.columns:
                    cols.append(coded[L].to_numpy(dtype=float))
                else:
                    raise StatsError(f"prediction table lacks column {c!r} (coded factor {L}); add it")
            return np.column_stack(cols)
        X = np.asarray(coded, dtype=float)
        if X.ndim == 1:
            X = X.reshape(1, -1)
        if X.shape[-1] != self.k:
            raise StatsError(f"prediction needs {self.k} coded factor value(s) per point, got {X.shape[-1]}")
        return X

    def predict(self, coded) -> np.ndarray:
        """Predicted response at coded points (DataFrame with the factor columns, or array (n, k))."""
        return _design_matrix(self._as_array(coded), self.terms) @ self.params

    def gradient(self, coded) -> np.ndarray:
        """d(prediction)/d(coded x) at each point, shape (n, k) — exact polynomial derivative."""
        X = self._as_array(coded)
        G = np.zeros_like(X)
        for b, term in zip(self.params[1:], self.terms):
            t = np.asarray(term)
            for j in range(self.k):
                if t[j] == 0:
                    continue
                e = t.copy()
                e[j] -= 1
                G[:, j] += b * t[j] * np.prod(X ** e.astype(float), axis=1)
        return G

    def equation(self, digits: int = 6) -> str:
        """The fitted equation in coded letters, e.g. ``y = 193.4 + 12.09*A - 3.961*B ...``."""
        s = f"{self.response} = {self.params[0]:.{digits}g}"
        for b, lab in zip(self.params[1:], self.term_labels):
            s += f" {'-' if b < 0 else '+'} {abs(b):.{digits}g}*{lab}"
        return s

    def to_frame(self) -> pd.DataFrame:
        """Coefficient table: coef, std_err, t, p per term (Intercept first)."""
        return self.table.copy()

    def anova(self) -> pd.DataFrame:
        """Design-Expert's ANOVA table (see :func:`anova_table`)."""
        return anova_table(self)

    def fit_statistics(self) -> dict[str, float | None]:
        """Design-Expert's fit statistics (see :func:`fit_statistics`)."""
        return fit_statistics(self)

    def intervals(self, coded, level: float = 0.95) -> pd.DataFrame:
        """Prediction with its t-based confidence and prediction intervals (see :func:`prediction_intervals`)."""
        return prediction_intervals(self, coded, level)

    def adequacy(self, alpha: float = 0.05) -> list[str]:
        """Reasons the model is not adequate for locating a target (empty: adequate; see :func:`adequacy`)."""
        return adequacy(self, alpha)

    def summary_lines(self) -> list[str]:
        """Fixed-width console text: the ANOVA table, the fit statistics and the coefficients (3-4 digits)."""
        return summary_lines(self)

    def to_dict(self) -> dict:
        """JSON-able summary (non-finite numbers become None)."""
        terms = [{"term": lab, "coef": _num(r.coef), "std_err": _num(r.std_err), "t": _num(r.t), "p": _num(r.p)}
                 for lab, r in self.table.iterrows()]

        def tab(a: pd.DataFrame):
            return [{"source": str(i), **{str(c): _num(v) for c, v in r.items()}} for i, r in a.iterrows()]

        return {
            "response": self.response, "factor_cols": list(self.factor_cols),
            "letters": dict(zip(self.letters, self.factor_cols)), "formula": self.formula,
            "equation": self.equation(), "n_runs": self.n_runs, "df_model": self.df_model,
            "df_resid": self.df_resid, "terms": terms, "r2": _num(self.r2), "adj_r2": _num(self.adj_r2),
            "press": _num(self.press), "pred_r2": _num(self.pred_r2), "model_F": _num(self.model_F),
            "model_p": _num(self.model_p), "lack_of_fit_F": _num(self.lack_of_fit_F),
            "lack_of_fit_p": _num(self.lack_of_fit_p),
            "lack_of_fit": {k: (v if isinstance(v, int) else _num(v)) for k, v in self.lack_of_fit.items()},
            "anova_type1": tab(self.anova_type1), "anova_type2": tab(self.anova_type2),
            "anova_type3": tab(self.anova_type3), "anova": tab(self.anova()),
            "fit_statistics": {k: _num(v) for k, v in self.fit_statistics().items()},
            "eliminated": [dict(e) for e in self.eliminated], "warnings": list(self.warnings),
        }


ANOVA_COLUMNS = ("sum_sq", "df", "mean_sq", "F", "p")


def anova_table(model: RSMResult) -> pd.DataFrame:
    """Design-Expert's ANOVA: rows Model, each term, Residual, Lack of Fit, Pure Error, Cor Total; columns
    ``sum_sq, df, mean_sq, F, p`` (index ``source``; NaN where a cell is empty or undefined).

    Model: ``SS_tot - SS_resid`` on ``p - 1`` df, ``F = MS_model / MS_resid``.  Terms: Type III (partial) sums of
    squares, the extra SS of adding the term last (statsmodels ``anova_lm(typ=3)``; ``= t² MS_resid`` for a 1-df
    term), which differ from the sequential ones when the terms are not orthogonal.  Lack of fit
    ``F = MS_lof / MS_pe``.  Cor Total: ``SS_tot`` on ``n - 1`` df.
    """
    nan = float("nan")

    def ms(ss, df):
        return ss / df if df > 0 else nan

    def f(v):
        return nan if v is None or not math.isfinite(float(v)) else float(v)

    rows = [("Model", model.ss_total - model.ss_resid, model.df_model,
             ms(model.ss_total - model.ss_resid, model.df_model), f(model.model_F), f(model.model_p))]
    exact = model.model_F is None  # zero residual: no F test for any term either
    for lab in model.term_labels:
        r = model.anova_type3.loc[lab]
        ss, df = float(r["sum_sq"]), int(r["df"])
        rows.append((lab, ss, df, ms(ss, df), nan if exact else f(r["F"]), nan if exact else f(r["PR(>F)"])))
    lof = model.lack_of_fit
    rows += [("Residual", model.ss_resid, model.df_resid, model.mse, nan, nan),
             ("Lack of Fit", lof["ss_lof"], lof["df_lof"], ms(lof["ss_lof"], lof["df_lof"]), f(lof["F"]),
              f(lof["p"])),
             ("Pure Error", lof["ss_pe"], lof["df_pe"], ms(lof["ss_pe"], lof["df_pe"]), nan, nan),
             ("Cor Total", model.ss_total, model.n_runs - 1, nan, nan, nan)]
    out = pd.DataFrame(rows, columns=["source", *ANOVA_COLUMNS]).set_index("source")
    out["df"] = out["df"].astype(int)
    return out


def fit_statistics(model: RSMResult) -> dict[str, float | None]:
    """Design-Expert's fit statistics: ``std_dev = sqrt(MS_resid)``, ``mean`` of the response,
    ``cv_pct = 100 std_dev / mean``, ``press``, ``r2``, ``adj_r2``, ``pred_r2`` (None when a leverage is 1) and
    ``adeq_precision = (max ŷ - min ŷ) / sqrt(V̄(ŷ))`` over the design points with ``V̄(ŷ) = p σ² / n`` (mean
    prediction variance; Design-Expert: above 4 the model discriminates).  None where undefined."""
    sd = math.sqrt(model.mse)
    mean = float(np.mean(model.y))
    yhat = model.predict(model.X)
    vbar = len(model.params) * model.mse / model.n_runs
    return {"std_dev": sd, "mean": mean, "cv_pct": 100 * sd / abs(mean) if mean != 0 else None,
            "press": model.press, "r2": _num(model.r2), "adj_r2": _num(model.adj_r2), "pred_r2": model.pred_r2,
            "adeq_precision": float((yhat.max() - yhat.min()) / math.sqrt(vbar)) if vbar > 0 else None}


def prediction_intervals(model: RSMResult, coded, level: float = 0.95) -> pd.DataFrame:
    """Predicted response at coded points with t-based intervals from the design matrix X of the fit:
    ``se_mean = s sqrt(x0'(X'X)^-1 x0)``, ``se_obs = s sqrt(1 + x0'(X'X)^-1 x0)``, ``s² = MS_resid``; confidence
    interval ``ŷ0 ± t se_mean``, prediction interval (one new run) ``ŷ0 ± t se_obs``, ``t = t(1-(1-level)/2,
    df_resid)``.  Columns ``predicted, se_mean, ci_lo, ci_hi, se_obs, pi_lo, pi_hi``."""
    from scipy import stats

    if not 0 < float(level) < 1:
        raise SpecError(f"interval level must be between 0 and 1, got {level}; give e.g. 0.95")
    D = _design_matrix(model.X, model.terms)
    D0 = _design_matrix(model._as_array(coded), model.terms)
    h0 = np.einsum("ij,ji->i", D0, np.linalg.solve(D.T @ D, D0.T))
    yhat = D0 @ model.params
    t = float(stats.t.ppf(0.5 + float(level) / 2, model.df_resid))
    se_mean = np.sqrt(model.mse * h0)
    se_obs = np.sqrt(model.mse * (1 + h0))
    return pd.DataFrame({"predicted": yhat, "se_mean": se_mean, "ci_lo": yhat - t * se_mean,
                         "ci_hi": yhat + t * se_mean, "se_obs": se_obs, "pi_lo": yhat - t * se_obs,
                         "pi_hi": yhat + t * se_obs})


def adequacy(model: RSMResult, alpha: float = 0.05) -> list[str]:
    """Why the model should not be trusted to locate a target (empty list: adequate).

    Design-Expert's checks: the model F test is not significant (p > ``alpha``) or undefined; predicted R² is
    negative or not defined (the model predicts a new run worse than the runs' mean does); lack of fit is
    significant (p < ``alpha``).
    """
    out = []
    if model.model_p is None:
        out.append("model has no F test (no terms left, or an exact fit): its significance is unknown")
    elif model.model_p > alpha:
        out.append(f"model not significant: F = {model.model_F:.4g}, p = {model.model_p:.3g} > {alpha:g}; the "
                   "surface does not explain the response better than its mean")
    if model.pred_r2 is None:
        out.append("predicted R² not defined (a run has leverage 1): how well the model predicts a new run is "
                   "unknown; replicate the centre point")
    elif model.pred_r2 < 0:
        out.append(f"predicted R² = {model.pred_r2:.3g} < 0: the model predicts a new run worse than the runs' "
                   "mean does")
    p_lof = model.lack_of_fit_p
    if p_lof is not None and p_lof < alpha:
        out.append(f"lack of fit significant: F = {model.lack_of_fit_F:.4g}, p = {p_lof:.3g} < {alpha:g}; the "
                   "quadratic misses structure that the replicates resolve")
    return out


def fmt_num(v, digits: int = 4, whole: bool = False, trim: bool = False) -> str:
    """A number for a table: ``digits`` significant digits (whole numbers from 10^digits up to 10^6, an exponent
    beyond), ``n/a`` for None/NaN/inf. ``whole``: a whole number below 10^6 without decimals (a count, a step);
    ``trim``: an exponent's mantissa without trailing zeros (1.5e6, not 1.500e6)."""
    if v is None or not math.isfinite(float(v)):
        return "n/a"
    v = float(v)
    if v == 0:
        return "0"
    if whole and v.is_integer() and abs(v) < 1e6:
        return str(int(v))
    mag = math.floor(math.log10(abs(v)))
    if not -3 <= mag < 6:
        m, e = f"{v:.{digits - 1}e}".split("e")
        return f"{m.rstrip('0').rstrip('.') if trim else m}e{int(e)}"
    return f"{v:.{max(0, digits - 1 - mag)}f}"


def fmt_p(p) -> str:
    """A p-value as Design-Expert prints it: 4 decimals, ``< 0.0001`` below that, ``n/a`` when undefined."""
    if p is None or not math.isfinite(float(p)):
        return "n/a"
    return "< 0.0001" if p < 1e-4 else f"{p:.4f}"


def _fixed_width(rows: Sequence[Sequence[str]], left: Sequence[int] = (0,)) -> list[str]:
    """Rows of cells as aligned text: columns ``left`` flush left, the others flush right."""
    widths = [max(len(c) for c in col) for col in zip(*rows)]
    return ["  ".join(c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))).rstrip()
            for r in rows]


_BLANK = {"Residual": ("F", "p"), "Pure Error": ("F", "p"), "Cor Total": ("mean_sq", "F", "p")}


def summary_lines(model: RSMResult) -> list[str]:
    """The ANOVA table, fit statistics and coefficients as fixed-width lines (see :meth:`RSMResult.summary_lines`)."""
    a = anova_table(model)
    rows = []
    for src, r in a.iterrows():
        blank = _BLANK.get(str(src), ())
        rows.append([str(src), fmt_num(r["sum_sq"]), str(int(r["df"])),
                     "" if "mean_sq" in blank else fmt_num(r["mean_sq"]), "" if "F" in blank else fmt_num(r["F"]),
                     "" if "p" in blank else fmt_p(r["p"])])
    coding = ", ".join(f"{L} = {c}" for L, c in zip(model.letters, model.factor_cols))
    lines = [f"ANOVA of {model.response}, Type III (partial) sums of squares; coded factors {coding}"]
    lines += _fixed_width([["source", "sum_sq", "df", "mean_sq", "F", "p"], *rows])
    st = fit_statistics(model)
    left = [("Std. Dev.", fmt_num(st["std_dev"])), ("Mean", fmt_num(st["mean"])), ("C.V. %", fmt_num(st["cv_pct"])),
            ("PRESS", fmt_num(st["press"]))]
    right = [("R²", fmt_num(st["r2"])), ("Adjusted R²", fmt_num(st["adj_r2"])),
             ("Predicted R²", fmt_num(st["pred_r2"])), ("Adeq Precision", fmt_num(st["adeq_precision"]))]
    lines.append("")
    lines += _fixed_width([[a0, a1, b0, b1] for (a0, a1), (b0, b1) in zip(left, right)], left=(0, 2))
    lines.append("")
    t = model.table
    lines += _fixed_width([["term", "coef", "std_err", "t", "p"],
                           *([str(i), fmt_num(r.coef), fmt_num(r.std_err), fmt_num(r.t), fmt_p(r.p)]
                             for i, r in t.iterrows())])
    return lines



def _lack_of_fit(X: np.ndarray, y: np.ndarray, ss_resid: float, df_resid: int) -> tuple[dict, list[str]]:
    """Pure error from runs at identical settings: ``SS_pe = Σ_g Σ (y - ȳ_g)^2``, ``df_pe = Σ (n_g - 1)``."""
    from scipy import stats

    keys = pd.DataFrame(np.round(X, 6)).apply(tuple, axis=1)
    g = pd.Series(y).groupby(keys.to_numpy())
    ss_pe = float(g.apply(lambda s: float(((s - s.mean()) ** 2).sum())).sum())
    df_pe = int((g.size() - 1).sum())
    ss_lof = float(ss_resid - ss_pe)
    df_lof = int(df_resid - df_pe)
    out: dict[str, Any] = {"ss_lof": max(ss_lof, 0.0), "df_lof": df_lof, "ss_pe": ss_pe, "df_pe": df_pe,
                           "n_groups": int(g.ngroups), "F": None, "p": None}
    warns = []
    if df_pe == 0:
        warns.append("lack of fit not tested: no replicated factor settings (add replicate centre points)")
    elif df_lof <= 0:
        warns.append("lack of fit not tested: the model uses every distinct setting (df_lof = 0)")
    elif ss_pe <= 1e-12 * max(1.0, ss_resid):
        warns.append("lack of fit not tested: replicates are identical (pure error is zero)")
    else:
        F = (max(ss_lof, 0.0) / df_lof) / (ss_pe / df_pe)
        out["F"] = float(F)
        out["p"] = float(stats.f.sf(F, df_lof, df_pe))
    return out, warns


def _fit_once(data: pd.DataFrame, y: np.ndarray, X: np.ndarray, terms: list[Term], letters, factor_cols,
              response: str, warns_in: Sequence[str], eliminated) -> RSMResult:
    from statsmodels.formula.api import ols
    from statsmodels.stats.anova import anova_lm

    p = len(terms) + 1
    n = len(y)
    if n < p + 1:
        raise StatsError(f"response-surface fit of {response!r}: {n} runs for {p} coefficients; "
                         f"need at least {p + 1} runs (add runs or drop terms)")
    D = _design_matrix(X, terms)
    rank = np.linalg.matrix_rank(D)
    if rank < p:
        raise StatsError(f"response-surface fit of {response!r}: the design cannot separate the {p} model terms "
                         f"(rank {rank}); squares need 3+ levels per factor (use a CCD) or drop terms")
    formula = "y ~ " + (" + ".join(term_formula(t, letters) for t in terms) if terms else "1")
    warns = list(warns_in)
    with _warnings.catch_warnings(), np.errstate(all="ignore"):
        _warnings.simplefilter("ignore")
        fit = ols(formula, data=data).fit()
        a1 = anova_lm(fit, typ=1) if terms else pd.DataFrame()
        a2 = anova_lm(fit, typ=2) if terms else pd.DataFrame()
        a3 = anova_lm(fit, typ=3).drop(index="Intercept") if terms else pd.DataFrame()
        hat = np.asarray(fit.get_influence().hat_matrix_diag)
    # map our term order onto statsmodels' columns by matching the design-matrix columns themselves
    exog = np.asarray(fit.model.exog)
    order = []
    for j in range(p):
        hits = [i for i in range(exog.shape[1]) if i not in order and np.allclose(exog[:, i], D[:, j])]
        if not hits:  # pragma: no cover - would mean the formula engine built a different design
            raise StatsError(f"response-surface fit: internal term mismatch for {formula!r}; report this")
        order.append(hits[0])
    labels = ["Intercept"] + [term_label(t, letters) for t in terms]
    params = np.asarray(fit.params)[order]
    bse = np.asarray(fit.bse)[order]
    tv = np.asarray(fit.tvalues)[order]
    pv = np.asarray(fit.pvalues)[order]
    table = pd.DataFrame({"coef": params, "std_err": bse, "t": tv, "p": pv}, index=pd.Index(labels, name="term"))
    norm_label = {re.sub(r"\s", "", term_formula(t, letters)): term_label(t, letters) for t in terms}

    def relabel(a: pd.DataFrame) -> pd.DataFrame:
        if a.empty:
            return a
        return a.rename(index={i: norm_label.get(re.sub(r"\s", "", str(i)), str(i)) for i in a.index})

    resid = y - D @ params
    ss_resid = float(resid @ resid)
    ss_total = float(((y - y.mean()) ** 2).sum())
    df_resid = n - p
    df_model = p - 1
    r2 = 1 - ss_resid / ss_total if ss_total > 0 else float("nan")
    adj_r2 = 1 - (ss_resid / df_resid) / (ss_total / (n - 1)) if ss_total > 0 else float("nan")
    press = pred_r2 = None
    if np.any(hat >= 1 - LEVERAGE_ONE_TOL):
        warns.append(f"predicted R² not computed: a run has leverage 1 (1 - h = {1 - float(hat.max()):.2g}; the "
                     "model interpolates it exactly)")
    else:
        press = float(np.sum((resid / (1 - hat)) ** 2))
        pred_r2 = 1 - press / ss_total if ss_total > 0 else None
    model_F = model_p = None
    if df_model > 0:
        if ss_resid <= 1e-12 * max(ss_total, 1e-300):
            warns.append("F tests undefined: the residual sum of squares is zero (exact fit)")
        else:
            from scipy import stats
            model_F = ((ss_total - ss_resid) / df_model) / (ss_resid / df_resid)
            model_p = float(stats.f.sf(model_F, df_model, df_resid))
    else:
        warns.append("model has no terms left (intercept only): no model F test")
    lof, lw = _lack_of_fit(X, y, ss_resid, df_resid)
    warns += lw
    return RSMResult(response, tuple(factor_cols), tuple(letters), tuple(terms), params, formula, table,
                     relabel(a1), relabel(a2), n, df_model, df_resid, ss_total, ss_resid, float(r2), float(adj_r2),
                     press, None if pred_r2 is None else float(pred_r2),
                     None if model_F is None else float(model_F), model_p, lof, X, y, hat,
                     tuple(eliminated), tuple(warns), fit, anova_type3=relabel(a3))


def fit_quadratic(df: pd.DataFrame, factor_cols: Sequence[str], response: str = "f_max_N",
                  elimination: bool = False, alpha: float = 0.10,
                  terms: Sequence[str] | None = None) -> RSMResult:
    """Fit the full quadratic (or the given ``terms``, e.g. ``["A", "B", "AB", "A^2", "A^2B"]``) on coded columns.

    ``elimination=True``: hierarchical backward elimination — repeatedly drop the term with the largest
    p > ``alpha`` among those not contained in another remaining term (``A`` stays while ``AB`` or ``A^2`` is in),
    refit, until every removable term has p <= alpha (Design-Expert's "alpha out", default 0.10).  Rows with a
    missing response are left out (warned).
    """
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 1:
        raise SpecError(f"elimination alpha must be a number between 0 and 1, got {alpha!r}; give e.g. 0.10 "
                        "(--alpha-out)")
    factor_cols = list(factor_cols)
    k = len(factor_cols)
    if k < 1 or k > 26:
        raise SpecError(f"response-surface fit: need 1..26 factor columns, got {k}")
    twice = sorted({c for c in factor_cols if factor_cols.count(c) > 1})
    if twice:
        raise SpecError(f"response-surface fit: factor column(s) {', '.join(twice)} given more than once; give each "
                        "coded column once (--factor-col)")
    missing = [c for c in [*factor_cols, response] if c not in df.columns]
    if missing:
        raise StatsError(f"response-surface table lacks column(s) {', '.join(missing)}; add them "
                         f"(columns present: {', '.join(map(str, df.columns))})")
    letters = list(string.ascii_uppercase[:k])
    warns = []
    d = df[[*factor_cols, response]].apply(pd.to_numeric, errors="coerce")
    bad = [c for c in factor_cols if d[c].isna().any()]
    if bad:
        raise StatsError(f"response-surface table: factor column(s) {', '.join(bad)} have missing or non-numeric "
                         "values; fill in every run's coded setting")
    n_missing = int(d[response].isna().sum())
    if n_missing:
        warns.append(f"{n_missing} run(s) without {response} were left out")
        d = d.dropna(subset=[response])
    X = d[factor_cols].to_numpy(dtype=float)
    y = d[response].to_numpy(dtype=float)
    data = pd.DataFrame(X, columns=letters)
    data["y"] = y
    term_list = quadratic_terms(k) if terms is None else [parse_term(t, k) for t in terms]
    if len(set(term_list)) != len(term_list):
        raise SpecError("response-surface fit: model terms repeat; list each term once")
    res = _fit_once(data, y, X, term_list, letters, factor_cols, response, warns, [])
    if not elimination:
        return res
    eliminated = []
    while res.terms:
        pvals = dict(zip(res.terms, res.table["p"].to_numpy()[1:]))
        cands = [t for t in res.terms if not any(_contains(o, t) for o in res.terms)
                 and np.isfinite(pvals[t]) and pvals[t] > alpha]
        if not cands:
            break
        worst = max(cands, key=lambda t: pvals[t])
        eliminated.append({"term": term_label(worst, letters), "p": float(pvals[worst])})
        term_list = [t for t in res.terms if t != worst]
        res = _fit_once(data, y, X, term_list, letters, factor_cols, response, warns, eliminated)
    return res
