"""A stage's manifest.json: what every stage records (campaign, template and engine) and how the next one reads it.

Each stage writes OUT/<stage>/manifest.json with ``base_manifest`` plus its own decisions; a later stage reads it
with ``read_manifest`` from the same OUT.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import SpecError
from . import deck, engine

if TYPE_CHECKING:
    from .campaign import Campaign


def base_manifest(camp: Campaign | None, stage: str) -> dict[str, Any]:
    """The stage, the deck template's hash and, with a campaign, its settings and the engine's versions."""
    m: dict[str, Any] = {"stage": stage, "template_hash": deck.template_hash()}
    if camp is not None:
        m.update(camp.manifest())
        try:
            m["engine"] = engine.versions()
        except Exception as exc:  # analysis-only use without the engine
            m["engine"] = {"error": str(exc)}
    return m


def read_manifest(out: Path, stage: str) -> dict[str, Any]:
    """OUT/<stage>/manifest.json; a SpecError naming the command to run when it is missing."""
    path = Path(out) / stage / "manifest.json"
    if not path.exists():
        raise SpecError(f"{path} not found: run `calib {stage.replace('_', '-')}` with the same --out first")
    return json.loads(path.read_text())
