from pathlib import Path

import pytest

from calib import engine
from calib.errors import EngineError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Every test session gets its own run store (packings are shared: they are deterministic and slow)."""
    import os

    store = tmp_path_factory.mktemp("store")
    os.environ["CALIB_STORE"] = str(store)
    yield


@pytest.fixture(scope="session")
def exe() -> str:
    """The calib-lmp engine (built on first use); engine tests are skipped where it cannot be built."""
    try:
        return str(engine.calib_lmp())
    except EngineError as exc:  # pragma: no cover - no LIGGGHTS on this machine
        pytest.skip(f"calib-lmp unavailable: {exc}")
