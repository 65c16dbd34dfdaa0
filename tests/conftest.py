"""Shared test set-up: everything runs on the Warp CPU device with 2-4 worlds."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("WARP_CACHE_PATH", str(Path.home() / ".cache" / "warp"))

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def salsa_dir() -> Path:
    folder = SHARED_DATA / "cmu_salsa"
    if not folder.is_dir():
        pytest.skip(f"real mocap not available at {folder}")
    return folder


def pytest_configure(config):
    import warp as wp

    wp.config.quiet = True
