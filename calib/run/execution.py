"""How and where runs execute: one frozen ``Execution``, made once by the command line and passed down unchanged to
every stage, the calibration and the loop (the runner and the packings take its fields)."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from calib.model.pack import cache_root


def default_store() -> Path:
    """The run store shared by every command (identical runs are never computed twice)."""
    return Path(os.environ.get("CALIB_STORE", cache_root() / "store"))


@dataclass(frozen=True)
class Execution:
    """Where runs are stored and how many run at once.

    ``jobs``: engines (and packings) at once locally, 0 = every core; ``store``: the run store, None =
    $CALIB_STORE or ~/.cache/calib/store; ``scheduler``: tcp://HOST:PORT of a Dask cluster, None = the local pool;
    ``quiet``: one log line per finished run instead of the progress bar; ``cache``: the packing cache folder,
    None = $CALIB_CACHE or ~/.cache/calib."""

    jobs: int = 0
    store: Path | None = None
    scheduler: str | None = None
    quiet: bool = False
    cache: Path | None = None

    @property
    def root(self) -> Path:
        """The run store these runs use (``store``, else the default)."""
        return self.store or default_store()
