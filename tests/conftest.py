"""Shared fixtures: the paper's two designs and their compiled simulators (compiled once per session)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def _session_cache(tmp_path_factory):
    """A compile cache private to the test session, so tests never depend on earlier runs (one
    for all pytest-xdist workers of the session: the cache is safe for concurrent builders)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / "gainbench-cache"
        folder.mkdir(mode=0o700, exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("gainbench-cache")
    old = os.environ.get("GAINBENCH_CACHE_DIR")
    os.environ["GAINBENCH_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("GAINBENCH_CACHE_DIR", None)
    else:
        os.environ["GAINBENCH_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def paper_linear():
    from gainbench.design.files import load_design
    return load_design(EXAMPLES / "paper_linear.toml")


@pytest.fixture(scope="session")
def paper_nonlinear():
    from gainbench.design.files import load_design
    return load_design(EXAMPLES / "paper_nonlinear.toml")


@pytest.fixture(scope="session")
def linear_sim(paper_linear):
    from gainbench.sim.simulator import Simulator
    return Simulator(paper_linear.closed_loop())


@pytest.fixture(scope="session")
def nonlinear_sim(paper_nonlinear):
    from gainbench.sim.simulator import Simulator
    return Simulator(paper_nonlinear.closed_loop())
