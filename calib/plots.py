"""The one figure helper: matplotlib's pyplot on the Agg backend, and an atomic save that closes the figure."""
from __future__ import annotations

from io import BytesIO
from pathlib import Path

from .io import atomic_write_bytes


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path, dpi: int = 110) -> Path:
    """Save ``fig`` to ``path`` atomically (format from the suffix, tight bounding box) and close it."""
    path = Path(path)
    buf = BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return atomic_write_bytes(path, buf.getvalue())
