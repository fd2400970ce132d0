"""calib.loop.compare on synthetic data with known truth (no engine): interval coverage, the null rate, ambiguity,
the level first, a one-condition miss, the off value never chosen, and assumed_cv with assumed_n."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import SpecError
from calib.loop.compare import (Effect, Signature, compare, decide, eiv_fit, level_test, paired_change,
                                signature_noise, structure)
from calib.loop.measured import MeasuredConfig, read_summary

SBAR = np.array([100.0, 140.0, 180.0, 230.0])
X = np.array([5.0, 6.0, 7.0, 8.0])
G = np.array([-30.0, -8.0, 12.0, 40.0])  # a signature with a pattern of its own (not a scale)
V = (0.05 * SBAR) ** 2
U = (0.1 * np.abs(G)) ** 2 / 3  # its paired noise, 3 packings


def _effect(g=G, u=U, sign=1, name="size", kind="physical", df=8.0):
    return Effect(name, "s", 0.0, 1.0, sign, kind, Signature(1.0, g, u, df))


def _draw(rng, beta, delta=0.1):
    g_hat = G + rng.normal(0, np.sqrt(U))
    r = SBAR * delta + beta * G + rng.normal(0, np.sqrt(V))
    return r, g_hat


@pytest.mark.slow  # a Monte-Carlo check of the claim's coverage or size: 14-46 s
def test_the_95_interval_of_the_strength_covers_the_truth():
    rng = np.random.default_rng(5)
    covered = 0
    n = 60
    for _ in range(n):
        r, g_hat = _draw(rng, 0.6)
        models = compare(r, V, 40.0, SBAR[:, None], None, [_effect(g_hat)])
        lo, hi = next(m for m in models if m.name == "size").ci95
        covered += lo <= 0.6 <= hi
    assert covered / n >= 0.90


@pytest.mark.slow  # a Monte-Carlo check of the claim's coverage or size: 14-46 s
def test_null_data_claim_an_effect_at_most_alpha_plus_two_se():
    rng = np.random.default_rng(11)
    n, claims = 200, 0
    for _ in range(n):
        r, g_hat = _draw(rng, 0.0)
        lev = level_test(r, V, SBAR, 40.0)
        st = structure(r, V, SBAR, 40.0, lev, {"x": (X, "numeric")})
        if st.structured:
            claims += decide(compare(r, V, 40.0, SBAR[:, None], None, [_effect(g_hat)])).best is not None
    rate = claims / n
    assert rate <= 0.05 + 2 * np.sqrt(0.05 * 0.95 / n)


def test_collinear_signatures_are_ambiguous_not_one_of_them():
    r = SBAR * 0.05 + 0.8 * G
    twin = G * 1.3 + np.array([0.5, -0.3, 0.2, -0.4])  # nearly collinear with G
    comp = decide(compare(r, V, 40.0, SBAR[:, None], None, [_effect(), _effect(twin, (0.1 * twin) ** 2 / 3,
                                                                               name="rind")]))
    assert comp.best is None and set(comp.ambiguous_with) == {"size", "rind"}
    assert "ambiguous between" in comp.statements[0]


def test_every_candidate_not_chosen_is_set_aside_in_words():
    """The comparison says why each effect was not chosen: the reverse sign, no significance against
    re-calibration alone, an untestable signature, a weaker fit, or no simulation at all (inert here, listed
    without a weight)."""
    r = SBAR * 0.05 + 0.8 * G
    flat, zigzag = np.array([0.0, 20.0, -20.0, 0.0]), np.array([10.0, -10.0, 10.0, -10.0])
    effs = [_effect(), _effect(-G, name="rind"), _effect(flat, (0.01 * flat) ** 2, 0, "anisotropy"),
            _effect(G * 0.01, (G * 0.1) ** 2, name="moisture"), _effect(zigzag, (0.01 * zigzag) ** 2, 0, "tilt"),
            Effect("rate", "s", 0.0, 1.0, 0, "physical", Signature(1.0, 0 * G, 0 * G, 0), "inert here")]
    comp = decide(compare(r, V, 40.0, SBAR[:, None], None, effs))
    why = {m.name: comp.verdict(m) for m in comp.models}
    assert comp.best == "size" and why["size"].startswith("the best supported explanation (Akaike weight")
    assert "reverse of this effect" in why["rind"]
    assert why["anisotropy"].startswith("not significant against re-calibration alone")
    assert why["moisture"].startswith("could not be tested") and comp.untested == ("moisture",)
    assert why["tilt"].startswith("less supported than size (likelihood ratio")
    rate = comp.model("rate")
    assert why["rate"] == "inert here" and not rate.scored and rate is comp.models[-1]
    assert sum(m.weight for m in comp.models if m.scored) == pytest.approx(1.0)
    assert why["as_is"] == why["recalibration"] == ""
    assert list(comp.to_frame()["verdict"]) == list(why.values())


def test_a_uniform_20_percent_miss_is_the_level_and_nothing_beyond_it():
    r = 0.25 * SBAR  # measured = 1.25 x simulated: the model is 20 % low everywhere
    lev = level_test(r, V, SBAR, 40.0)
    assert lev.off and lev.relative_level == pytest.approx(-0.2, abs=1e-9)
    assert lev.ci95[0] < -0.2 < lev.ci95[1]
    assert lev.t > 0 > lev.t_level == lev.to_dict()["t_level"] and "t -" in lev.sentence()  # t has the level's sign
    st = structure(r, V, SBAR, 40.0, lev, {"x": (X, "numeric")})
    assert not st.structured and st.family[0].p_value == pytest.approx(1.0)


def test_a_miss_at_the_middle_condition_is_structured():
    s3, x3 = SBAR[:3], X[:3]
    v3 = V[:3]
    r = np.array([0.0, 0.2 * s3[1], 0.0])
    lev = level_test(r, v3, s3, 40.0)
    st = structure(r, v3, s3, 40.0, lev, {"x": (x3, "numeric")})
    slope = next(t for t in st.family if t.test.startswith("x"))
    assert st.structured and st.family[0].significant
    assert slope.p_value > 0.05  # the trend test alone has no power against (0, d, 0)


def test_an_effect_whose_interval_holds_its_off_value_is_never_chosen():
    rng = np.random.default_rng(2)
    r = SBAR * 0.05 + 0.05 * G + rng.normal(0, np.sqrt(V))  # a strength too small to tell from off
    m = next(m for m in compare(r, V, 40.0, SBAR[:, None], None, [_effect()]) if m.name == "size")
    assert m.ci95[0] <= 0.0 <= m.ci95[1]
    assert decide(compare(r, V, 40.0, SBAR[:, None], None, [_effect()])).best is None


def test_a_two_sided_effect_finds_a_negative_strength():
    r = SBAR * 0.02 - 0.7 * G
    one = decide(compare(r, V, 40.0, SBAR[:, None], None, [_effect(sign=1)]))
    two = compare(r, V, 40.0, SBAR[:, None], None, [_effect(sign=0)])
    m = next(m for m in two if m.name == "size")
    assert one.best is None  # a one-sided effect cannot go there
    assert decide(two).best == "size" and m.strength == pytest.approx(-0.7, abs=0.1) and m.ci95[1] < 0


@pytest.mark.slow  # a Monte-Carlo check of the claim's coverage or size: 14-46 s
def test_every_simulated_strength_is_used_and_a_saturating_response_keeps_its_truth():
    """The change saturates, c(s) = G s / (s + 0.25): the moderate probe (0.25) is in its near-linear part, the far
    one (4) past the knee. From the far probe alone the linear fit puts the truth 0.2 at about 1.9; through every
    simulated strength (Effect.response) the 95 % interval holds it in >= 90 % of 60 data sets."""
    rng = np.random.default_rng(8)

    def change(s):
        return G * s / (s + 0.25)

    def sig(s):
        c = change(s)
        return Signature(s, c + rng.normal(0, 0.1 * np.abs(c) / np.sqrt(3)), (0.1 * np.abs(c)) ** 2 / 3, 8.0)

    n, curve, line = 60, 0, 0
    for _ in range(n):
        r = SBAR * 0.1 + change(0.2) + rng.normal(0, np.sqrt(V))
        far, mod = sig(4.0), sig(0.25)
        both = Effect("size", "s", 0.0, 4.0, 1, "physical", far, others=(mod,))
        m = next(m for m in compare(r, V, 40.0, SBAR[:, None], None, [both]) if m.name == "size")
        curve += m.ci95[0] <= 0.2 <= m.ci95[1]
        one = dataclasses.replace(both, others=())
        m1 = next(m for m in compare(r, V, 40.0, SBAR[:, None], None, [one]) if m.name == "size")
        line += m1.ci95[0] <= 0.2 <= m1.ci95[1]
    assert curve / n >= 0.90
    assert line / n < 0.5  # the strongest probe alone is biased: what the test guards against


def test_one_probe_gives_the_linear_explanation():
    e = _effect()
    for b in (-0.5, 0.0, 0.3, 2.0):
        g, u = e.response(b)
        assert np.allclose(g, b * G) and np.allclose(u, b ** 2 * U)


def test_the_separating_condition_without_a_measurement_cv_assumes_ten_percent():
    from calib.loop.compare import separating_condition

    a, b = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.5, 3.0])
    said = separating_condition(["c1", "c2", "c3"], a, b, np.array([10.0, 10.0, 10.0]), float("nan"),
                                np.array([0.001, float("nan"), 0.001]))
    # n = (cv ybar)^2 / ((d / z)^2 - vs) with cv 0.1, ybar 10, d 0.5, z 2.8 and vs NaN at c2 taken as 0: 32
    assert said.startswith("c2 separates them most") and "about 32 specimens" in said and "assumed" in said


def test_signature_noise_widens_the_interval():
    r = SBAR * 0.1 + 0.6 * G
    exact = next(m for m in compare(r, V, 40.0, SBAR[:, None], None, [_effect(u=0 * U)]) if m.name == "size")
    noisy = next(m for m in compare(r, V, 40.0, SBAR[:, None], None, [_effect(u=25 * U)]) if m.name == "size")
    assert np.diff(noisy.ci95)[0] > 1.2 * np.diff(exact.ci95)[0]


def test_eiv_fit_without_noise_in_the_regressors_is_gls():
    r = SBAR * 0.1 + 0.6 * G
    nll, beta, delta = eiv_fit(r, V, SBAR[:, None], None, G, None)
    X2 = np.column_stack([SBAR, G]) / np.sqrt(V)[:, None]
    ref = np.linalg.lstsq(X2, r / np.sqrt(V), rcond=None)[0]
    assert beta == pytest.approx(ref[1], rel=1e-6) and delta[0] == pytest.approx(ref[0], rel=1e-6)


def test_paired_change_and_its_variance():
    import pandas as pd

    off = pd.DataFrame({"condition": ["a"] * 3, "seed": [1, 2, 3], "status": "ok", "f": [10.0, 12.0, 8.0]})
    on = off.assign(f=off["f"] * np.array([1.1, 1.2, 1.0]))
    mean, var, m = paired_change(on, off, "f", ["a"])
    d = 10.0 * np.array([0.1, 0.2, 0.0])
    assert mean[0] == pytest.approx(d.mean()) and var[0] == pytest.approx(d.var(ddof=1) / 3) and m[0] == 3
    u, df, paired = signature_noise(var, m, np.array([99.0]))
    assert paired and df == 2 and u[0] == pytest.approx(var[0])
    u1, df1, paired1 = signature_noise(np.array([np.nan]), np.array([1.0]), np.array([99.0]))
    assert not paired1 and u1[0] == 99.0


def test_assumed_cv_with_assumed_n_gives_the_measurement_a_variance(tmp_path):
    from calib.loop.residuals import noise_model

    p = tmp_path / "t8.csv"
    p.write_text("diameter_mm,f_max_N\n13,151\n15,199\n17,241\n")
    plain = read_summary(p, MeasuredConfig())
    with pytest.raises(SpecError, match="assumed_n"):
        read_summary(p, MeasuredConfig(assumed_cv=0.1))
    meas = read_summary(p, MeasuredConfig(assumed_cv=0.1, assumed_n=10))
    ym, ysd, yn = meas.values("f_max_N")
    sm = np.array([160.0, 200.0, 230.0])
    nm = noise_model(ym, ysd, yn, sm, 0.1 * sm, np.full(3, 8.0))
    assert np.allclose(nm.vm, (0.1 * ym) ** 2 / 10)
    y0, sd0, n0 = plain.values("f_max_N")
    assert np.all(noise_model(y0, sd0, n0, sm, 0.1 * sm, np.full(3, 8.0)).vm == 0)
    assert any("ASSUMPTION" in s and "assumed_n" in s for s in meas.statements)
