"""The whole loop on the synthetic simulator, over many measured data sets with a known truth: the 95 % interval of
the chosen strength covers the planted one, and null data rarely get an effect (no engine; slow)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib import loop
from tests.test_loop_fakes import fake_f_max, fake_simulator, make_specimens

pytestmark = [pytest.mark.slow, pytest.mark.long]  # about 8 min: make test-all
SPEC = Path(__file__).resolve().parents[1] / "campaigns" / "loop_tiny.toml"
N_SETS = 50


@pytest.fixture(scope="module")
def tiny():
    camp, cfg = loop.load(SPEC)
    return camp, cfg, dict(camp.model.params)


def _loop(tmp_path: Path, tiny, truth, seed: int):
    camp, cfg, model = tiny
    conds = [{"diameter_mm": 6.0, "moisture_pct": m} for m in (10.0, 17.0, 30.0)]
    d = make_specimens(tmp_path / f"m{seed}", conds, truth, n=4, cv=0.05, seed=seed)
    return loop.run_loop(camp, d, tmp_path / f"o{seed}", cfg, simulate=fake_simulator(model), write=False)


def test_the_chosen_strengths_interval_covers_the_truth(tmp_path, tiny):
    _, _, model = tiny
    truth = lambda c: fake_f_max({**model, **c, "moisture_strength_slope": -0.07}, 7, noise=0)  # noqa: E731
    hits, chosen = 0, 0
    for k in range(N_SETS):
        res = _loop(tmp_path, tiny, truth, 1000 + k)
        if res.chosen == "moisture":
            chosen += 1
            lo, hi = res.recalibration.ci95
            hits += lo <= -0.07 <= hi
    assert chosen >= 0.9 * N_SETS
    assert hits >= 0.9 * chosen


def test_null_data_rarely_get_an_effect(tmp_path, tiny):
    _, _, model = tiny
    truth = lambda c: fake_f_max({**model, **c}, 7, noise=0)  # noqa: E731
    claims = sum(_loop(tmp_path, tiny, truth, 2000 + k).chosen is not None for k in range(N_SETS))
    assert claims / N_SETS <= 0.05 + 2 * np.sqrt(0.05 * 0.95 / N_SETS)
