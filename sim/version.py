"""The installed gainbench's version: the one place it is read (files it writes carry it)."""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["GAINBENCH_VERSION"]

try:
    GAINBENCH_VERSION = version("gainbench")
except PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
    GAINBENCH_VERSION = "0+unknown"
