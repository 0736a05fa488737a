"""Markers for tests that need an optional extra, and a fixture that keeps the bounds store out."""
from __future__ import annotations

import importlib.metadata as metadata

import pytest

from gainbench.design.model_bounds import clear_caches

__all__ = ["has_package", "needs_mujoco", "needs_robots", "no_bounds_store"]


def has_package(name: str) -> bool:
    """Whether the distribution ``name`` is installed."""
    try:
        metadata.distribution(name)
    except metadata.PackageNotFoundError:
        return False
    return True


needs_robots = pytest.mark.skipif(not has_package("example-robot-data"),
                                  reason="example-robot-data (gainbench[robots]) not installed")
needs_mujoco = pytest.mark.skipif(not has_package("mujoco"), reason="mujoco (gainbench[mujoco]) not installed")


@pytest.fixture
def no_bounds_store(monkeypatch):
    """Model bounds computed afresh: the disk store off, this process's caches cleared before and after."""
    monkeypatch.setenv("GAINBENCH_BOUNDS_STORE", "0")
    clear_caches()
    yield
    clear_caches()
