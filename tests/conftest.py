"""Shared fixtures: the real data folder from DASHVO_DATA."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared real-data folder; tests that need it skip when DASHVO_DATA is unset."""
    value = os.environ.get("DASHVO_DATA")
    if not value:
        pytest.skip("DASHVO_DATA is not set: real-data tests need ../shared/data")
    path = Path(value).resolve()
    if not path.is_dir():
        pytest.fail(f"DASHVO_DATA={value} is not a folder")
    return path
