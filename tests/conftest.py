"""Shared fixtures. Real recordings live in ../shared/data; tests that need them skip without it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import pmx  # noqa: F401  (sets MUJOCO_GL for headless rendering before mujoco is imported)

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("PMX_SHARED_DATA", REPO.parent / "shared" / "data"))


def shared_file(rel: str) -> Path:
    path = SHARED_DATA / rel
    if not path.is_file():
        pytest.skip(f"real recording {path} is absent (../shared/data not laid out here)")
    return path


@pytest.fixture
def shared():
    return shared_file
