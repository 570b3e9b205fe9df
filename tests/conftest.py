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


@pytest.fixture(scope="module")
def fast_compile():
    """For modules of tiny models, where compile time dominates: skip XLA's heavy optimisations
    while the module runs (use with ``pytestmark = pytest.mark.usefixtures("fast_compile")``)."""
    import jax
    old = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", old)
