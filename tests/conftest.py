"""Shared fixtures: where ../shared is, and skipping cleanly when it is absent."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """``$HAUL_SHARED`` or ``../shared`` beside the repository."""
    return Path(os.environ.get("HAUL_SHARED", REPO.parent / "shared")).resolve()


@pytest.fixture(scope="session")
def shared() -> Path:
    d = shared_dir()
    if not (d / "data").is_dir():
        pytest.skip(f"real datasets not available: {d}/data is absent (set HAUL_SHARED to the shared folder)")
    return d


@pytest.fixture(scope="session")
def shared_data(shared: Path) -> Path:
    return shared / "data"
