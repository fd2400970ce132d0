"""calib calibrate: sequential GP calibration on an analytic response with seed noise, and once on the engine."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from calib.calibrate import CalibrationInputError, calibrate, parse_factor
from calib.calibrate.settings import build
from calib.cli.calibrate import register
from calib.design.factors import Factor
from calib.errors import CalibError
from calib.model.campaign import load
from calib.model.seeds import rng
from calib.run.execution import Execution

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny_campaign.toml"
FACTORS = [Factor("kn", 5e3, 8e4), Factor("ks", 2e4, 5e5)]


def eps(seed, *params):
    """Seed-like noise: deterministic in (seed, parameters) as an engine run is, independent between runs."""
    return rng(int(seed), "test-noise:" + ":".join(f"{p:.9g}" for p in params)).standard_normal()


def truth(kn, ks):
    return 100.0 * (kn / 2e4) ** 0.8 * (ks / 1e5) ** 0.2


class Analytic:
    """F = 100 (kn/2e4)^0.8 (ks/1e5)^0.2 (1 + noise eps(seed, kn, ks)); records the size of every call."""

    def __init__(self, noise=0.02):
        self.noise, self.calls = noise, []

    def __call__(self, rows, stage):
        assert list(rows.columns) == ["kn", "ks", "seed"] and stage == "calibrate"
        self.calls.append(len(rows))
        return answer(rows, [truth(r.kn, r.ks) * (1 + self.noise * eps(r.seed, r.kn, r.ks)) for r in rows.itertuples()])


def answer(rows, f_max):
    """A simulate's answer: the rows with ``f_max_N``, and status and reason as the engine's row runner gives them."""
    f_max = np.asarray(f_max, float)
    return rows.assign(f_max_N=f_max, status=np.where(np.isfinite(f_max), "ok", "failed"), reason="")


def truth_contour(target=100.0):
    ks = np.geomspace(2e4, 5e5, 41)
    kn = 2e4 * (target / 100.0 / (ks / 1e5) ** 0.2) ** (1 / 0.8)
    keep = (kn >= 5e3) & (kn <= 8e4)
    return pd.DataFrame({"kn": kn[keep], "ks": ks[keep]})


@pytest.fixture(scope="module")
def met(tmp_path_factory):
    sim = Analytic()
    out = tmp_path_factory.mktemp("cal")
    res = calibrate(build(None, out, factors=FACTORS, target=100.0, budget=30, batch=2, simulate=sim,
                          seeds=[1, 2, 3]))
    return res, sim, out


def test_reaches_the_target_early_inside_the_consistent_set(met):
    res, sim, out = met
    assert res.stopped_because == "target met"
    assert res.runs_used < res.budget and res.runs_used == sum(sim.calls) == len(res.runs)
    assert res.final_error <= res.tol
    assert res.probability >= res.confidence
    c = res.chosen_actual
    assert abs(truth(c["kn"], c["ks"]) - 100) / 100 <= 2 * res.tol  # the noise-free response there, too
    assert res.is_consistent(c)[0]
    for name, e in res.consistent["extent"].items():
        assert e["min"] <= c[name] <= e["max"]
    # the consistent set contains the true contour, and is elongated along it: the kn/ks trade-off
    assert res.is_consistent(truth_contour()).mean() >= 0.9
    assert res.consistent["correlation"]["kn~ks"] < -0.7
    assert "unidentifiable along a contour" in res.statement
    # and is not the whole region: a point far off the contour is excluded
    assert not res.is_consistent({"kn": 7e4, "ks": 4e5})[0]


def test_outputs(met):
    res, _, out = met
    d = out / "calibrate"
    for name in ("calibrate.json", "calibrate.csv", "calibrate.png", "manifest.json"):
        assert (d / name).stat().st_size > 0, name
    info = json.loads((d / "calibrate.json").read_text())
    assert info["stopped_because"] == "target met" and info["runs_used"] == res.runs_used
    assert set(info["chosen"]["coded"]) == {"kn", "ks"}
    assert info["history"][0]["batch"] == 0 and "predicted_sd_N" in info["history"][-1]["best"]
    assert "kn" in info["consistent_set"]["extent"] and "kn~ks" in info["consistent_set"]["correlation"]
    runs = pd.read_csv(d / "calibrate.csv")
    assert len(runs) == res.runs_used
    assert {"batch", "role", "kn", "ks", "kn_coded", "ks_coded", "seed", "f_max_N", "status"} <= set(runs.columns)
    np.testing.assert_allclose(runs["kn_coded"], np.log10(runs["kn"] / np.sqrt(5e3 * 8e4)) / np.log10(4))


def test_batches_keep_every_core_busy():
    sim = Analytic()
    res = calibrate(build(None, None, factors=FACTORS, target=1e4, budget=15, batch=4, n_init=4, simulate=sim))
    assert sim.calls == [4, 4, 4, 3]  # start, full batches, the last cut to the budget
    sizes = res.runs.groupby("batch").size().tolist()
    assert sizes == sim.calls
    # a batch's points are distinct (penalised apart), not one point four times
    b1 = res.runs[res.runs["batch"] == 1][["kn_coded", "ks_coded"]].round(6).drop_duplicates()
    assert len(b1) >= 3


def test_unreachable_target_spends_the_budget():
    sim = Analytic()
    res = calibrate(build(None, None, factors=FACTORS, target=1e4, budget=12, batch=2, simulate=sim))
    assert res.stopped_because == "budget spent"
    assert res.runs_used == 12 == sum(sim.calls)
    assert res.consistent["n_consistent"] == 0
    assert "no parameter values" in res.statement
    assert res.final_error > 0.5


def test_failed_runs_are_counted_and_left_out():
    def flaky(rows, stage):
        return answer(rows, [np.nan if r.kn > 5e4 else truth(r.kn, r.ks) for r in rows.itertuples()])

    res = calibrate(build(None, None, factors=FACTORS, target=100.0, budget=20, batch=2, n_init=8,
                          simulate=flaky))
    failed = res.runs[res.runs["status"] == "failed"]
    assert len(failed) >= 1 and res.final_error <= res.tol


def test_log_factor_searched_in_log_space():
    res = calibrate(build(None, None, factors=[Factor("a", 1.0, 100.0)], target=50.0, budget=20, batch=3,
                          simulate=lambda rows, stage: answer(rows, 50 * (rows["a"] / 10.0) ** 1.5)))
    assert res.stopped_because == "target met"
    assert res.chosen_actual["a"] == pytest.approx(10.0, rel=0.03)
    assert res.runs["a_coded"].between(-1, 1).all()


@pytest.mark.parametrize("kw,words", [
    ({"tol": 0}, "--tol"),
    ({"tol": -0.1}, "--tol"),
    ({"budget": 4, "n_init": 6}, "--budget"),
    ({"factors": ["nope"]}, "unknown factor"),
    ({"confidence": 1.5}, "--confidence"),
    ({"batch": 0}, "--batch"),
    ({"target": -5.0}, "target"),
    ({"n_init": 1}, "--n-init"),
])
def test_bad_input_raises_one_line(kw, words):
    camp = load(TINY)
    with pytest.raises(CalibrationInputError) as e:
        calibrate(build(camp, None, simulate=Analytic(), **kw))
    assert isinstance(e.value, CalibError) and words in str(e.value) and "\n" not in str(e.value)


def test_parse_factor():
    camp = load(TINY)
    assert parse_factor("pb_ten") == "pb_ten"
    f = parse_factor("ball_facet_ks:1e4:1e5", camp)
    assert (f.name, f.low, f.high, f.scale) == ("ball_facet_ks", 1e4, 1e5, "log")
    for bad in ("nope:1:2", "ball_facet_ks:1e4", "ball_facet_ks:a:b", "ball_facet_ks:1e5:1e4"):
        with pytest.raises(CalibrationInputError):
            parse_factor(bad, camp)


def _app():
    app = typer.Typer()
    register(app)

    @app.command()
    def _other() -> None:  # a second command so typer keeps "calibrate" as a sub-command name
        pass

    return app


def test_cli_bad_input(tmp_path):
    res = CliRunner().invoke(_app(), ["calibrate", str(TINY), "--out", str(tmp_path), "--tol", "0"])
    assert isinstance(res.exception, CalibrationInputError)
    res = CliRunner().invoke(_app(), ["calibrate", str(TINY), "--out", str(tmp_path), "--factor", "nope"])
    assert isinstance(res.exception, CalibrationInputError)
    res = CliRunner().invoke(_app(), ["calibrate", str(TINY), "--out", str(tmp_path), "--one-packing",
                                      "--fresh-seeds"])
    assert isinstance(res.exception, CalibrationInputError) and "--one-packing" in str(res.exception)
    assert not (tmp_path / "calibrate").exists()


@pytest.mark.engine
@pytest.mark.slow
def test_calibrate_on_the_engine(tmp_path):
    res = CliRunner().invoke(_app(), ["calibrate", str(TINY), "--out", str(tmp_path), "--jobs", "2",
                                      "--budget", "6", "--n-init", "4", "--quiet"])
    assert res.exit_code == 0, (res.output, res.exception)
    d = tmp_path / "calibrate"
    for name in ("calibrate.json", "calibrate.csv", "calibrate.png", "manifest.json", "results.csv"):
        assert (d / name).exists(), name
    info = json.loads((d / "calibrate.json").read_text())
    assert 4 <= info["runs_used"] <= 6 and info["batch"] == 2
    runs = pd.read_csv(d / "calibrate.csv")
    assert len(runs) == info["runs_used"] and (runs["status"] != "failed").sum() >= 2
    full = pd.read_csv(d / "results.csv")  # the runner's record of every run, not only the last batch
    assert len(full) == info["runs_used"] and set(full["stage"]) == {"calibrate"}
    assert "chosen:" in res.output


@pytest.mark.engine
@pytest.mark.slow
@pytest.mark.long  # make test-all: calibrate on the engine is test_calibrate_on_the_engine, a repeated run test_run.py
def test_one_packing_on_the_engine_is_deterministic(tmp_path):
    """--one-packing rests on the engine being deterministic on one packing: the chosen run, computed again from
    scratch (a fresh store), gives the same F_max to the last digit, and every run used seed 1."""
    camp = load(TINY)
    res = calibrate(build(camp, tmp_path / "a", budget=6, batch=2, n_init=4, one_packing=True,
                          execution=Execution(jobs=2, store=tmp_path / "s1", quiet=True)))
    assert set(res.runs["seed"]) == {camp.seeds[0]} and res.simulated_n == 1
    again = calibrate(build(camp, tmp_path / "b", budget=4, batch=2, n_init=4, one_packing=True,
                            execution=Execution(jobs=2, store=tmp_path / "s2", quiet=True)))
    first4 = res.runs.head(4)
    assert np.array_equal(first4["f_max_N"].to_numpy(), again.runs["f_max_N"].to_numpy())
    assert np.array_equal(first4[[f"{f.name}_coded" for f in res.factors]].to_numpy(),
                          again.runs[[f"{f.name}_coded" for f in res.factors]].to_numpy())


def test_fresh_seeds_give_every_run_its_own_seed():
    res = calibrate(build(None, None, factors=FACTORS, target=100.0, budget=10, batch=2, simulate=Analytic(),
                          seeds=[1, 2], fresh_seeds=True))
    assert res.runs["seed"].is_unique
    cycled = calibrate(build(None, None, factors=FACTORS, target=1e4, budget=10, batch=2, simulate=Analytic(),
                             seeds=[1, 2]))
    assert set(cycled.runs.loc[cycled.runs["role"] != "replicate", "seed"]) <= {1, 2, 1001, 1002}


class LuckyAnalytic(Analytic):
    """Analytic, except that the first run of the third batch hits the target exactly (a lucky run, by design)."""

    def __call__(self, rows, stage):
        out = super().__call__(rows, stage)
        if len(self.calls) == 3:
            out.loc[out.index[0], "f_max_N"] = 100.0
        return out


def test_a_lucky_run_alone_does_not_stop_it():
    """10 % seed scatter, 2 % tol: a single run within tol (here made so) does not make the seed-averaged response
    90 % sure in 16 runs, so the rule (P >= confidence AND a run within tol) must spend the budget."""
    res = calibrate(build(None, None, factors=FACTORS, target=100.0, budget=16, batch=2,
                          simulate=LuckyAnalytic(noise=0.10)))
    lucky = (res.runs["f_max_N"] - 100).abs() <= 2
    assert lucky.any()
    assert res.stopped_because == "budget spent" and res.runs_used == 16
    assert res.probability < res.confidence
    assert 0.04 < res.noise_sd_rel < 0.25  # the scatter is seen, not interpolated


def test_one_packing_runs_one_seed_never_replicates_and_stops_at_a_run_within_tol():
    """One packing makes the response deterministic (5 % 'packing' roughness, frozen): every run takes the first
    seed, no point is run twice, and it stops at the first batch that holds a run within tol; that run is the
    answer, and its error is the run's own."""
    sim = Analytic(noise=0.05)
    res = calibrate(build(None, None, factors=FACTORS, target=250.0, budget=30, batch=2, simulate=sim,
                          seeds=[7, 8], one_packing=True))
    t = res.runs
    assert set(t["seed"]) == {7}
    assert not t["role"].str.contains("replicate").any()
    assert not t[["kn_coded", "ks_coded"]].round(6).duplicated().any()
    assert res.stopped_because == "target met" and res.one_packing
    err = (t["f_max_N"] - 250.0).abs() / 250.0
    assert res.final_error == pytest.approx(err.min()) and err.min() <= 0.02
    hit = int(np.flatnonzero(err.to_numpy() <= 0.02)[0])
    assert res.runs_used == len(t) == int((t["batch"] <= t.loc[hit, "batch"]).sum())  # stopped at that batch
    assert res.runs_used < 30 and all(c <= 2 for c in sim.calls[1:])
    assert res.simulated_n == 1 and any("one packing" in w for w in res.warnings)


def test_one_packing_and_fresh_seeds_are_refused():
    with pytest.raises(CalibrationInputError, match="--one-packing"):
        calibrate(build(None, None, factors=FACTORS, target=100.0, budget=10, simulate=Analytic(),
                        fresh_seeds=True, one_packing=True))
