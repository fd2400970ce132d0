"""Decks: LIGGGHTS input files rendered from the Jinja templates in templates/ (StrictUndefined: a missing
variable is an error, never an empty string)."""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Any, Mapping

import jinja2

TEMPLATES = Path(__file__).resolve().parents[2] / "templates"


@functools.lru_cache(maxsize=1)
def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def render(name: str, variables: Mapping[str, Any]) -> str:
    return _env().get_template(name).render(**variables)


def template_hash() -> str:
    """Hash of every template (goes into stage manifests)."""
    h = hashlib.sha256()
    for path in sorted(TEMPLATES.glob("*.j2")):
        h.update(path.name.encode() + path.read_bytes())
    return h.hexdigest()[:16]
