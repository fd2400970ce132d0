from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Every test session gets its own run store (packings are shared: they are deterministic and slow)."""
    import os

    store = tmp_path_factory.mktemp("store")
    os.environ["CALIB_STORE"] = str(store)
    yield
