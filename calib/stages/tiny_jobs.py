"""Job factory for the runner benchmark: n distinct real tiny-straw runs (campaigns/tiny.toml, pb_ten varied)."""
from __future__ import annotations

from pathlib import Path

from ..model import simulate, spec
from ..model.pack import make_packing

TINY = Path(__file__).resolve().parents[2] / "campaigns" / "tiny.toml"


def make(n: int, workdir: Path) -> list:
    base = spec.load(TINY)
    packing = make_packing(base.params)
    return [simulate.build_job(base.with_values({"pb_ten": 5e4 * (1 + 0.01 * k)}), stage="bench",
                               label={"k": k}, packing=packing) for k in range(n)]
