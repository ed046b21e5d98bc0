"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA_DIR = Path(__file__).parent / "data"
PROJECT_DIR = Path(__file__).parent.parent


@pytest.fixture
def data_dir() -> Path:
    return DATA_DIR
