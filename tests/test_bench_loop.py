"""bench/bench_loop.py's wiring without the engine: --set makes "today" (the truth's model and today's loop), each
--variant goes on top of it, and bench_loop.json records both; the loop itself is replaced by a stand-in."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import bench.bench_loop as bl

EXPLICIT = ["pb_dashpot=explicit", "implicit_sweeps=0", "contact_dashpot=explicit", "facet_shear_damping=1"]


def test_set_makes_today_and_variants_go_on_top(tmp_path, monkeypatch):
    seen: dict[str, Any] = {}

    def twin(camp, name, folder, store, spec, n):
        seen["truth"] = dict(camp.model.params)
        return folder, 3

    def loop(camp, cfg, data, out, store):
        seen[out.name] = dict(camp.model.params)
        return {"wall_s": 10.0 if out.name == "today" else 4.0, "runs": {"baseline": 1}, "total_runs": 1,
                "steps": 100, "run_wall_s": 5.0, "packings_per_condition": [3], "packings_stopped": "ratio",
                "chosen": None, "strength_key": None, "strength": None, "strength_ci95": None,
                "rmse_before": 0.1, "rmse_confirmed": None}

    monkeypatch.setattr(bl, "lab_twin", twin)
    monkeypatch.setattr(bl, "one_loop", loop)
    args = [a for kv in EXPLICIT for a in ("--set", kv)]
    assert bl.main([*args, "--variant", "ic:pb_dashpot=implicit,implicit_sweeps=2,contact_dashpot=implicit,"
                    "facet_shear_damping=0", "--out", str(tmp_path)]) == 0
    for who in ("truth", "today"):
        assert (seen[who]["pb_dashpot"], seen[who]["contact_dashpot"]) == ("explicit", "explicit")
        assert (seen[who]["implicit_sweeps"], seen[who]["facet_shear_damping"]) == (0, 1.0)
    assert (seen["ic"]["pb_dashpot"], seen["ic"]["contact_dashpot"], seen["ic"]["implicit_sweeps"]) == \
        ("implicit", "implicit", 2)
    shipped = bl.loop.load(bl.SPEC)[0].model.params  # loop_tiny.toml as shipped is the implicit scheme
    assert all(seen["ic"][k] == shipped[k] for k in ("pb_dashpot", "contact_dashpot", "implicit_sweeps",
                                                      "facet_shear_damping"))
    out = json.loads((Path(tmp_path) / "bench_loop.json").read_text())
    assert out["set"] == EXPLICIT and out["speedup"] == 2.5
