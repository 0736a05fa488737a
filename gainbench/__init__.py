"""gainbench: gain optimisation and design workbench for PD+ robot-manipulator controllers.

The public API, importable from here (loaded on first use, so ``import gainbench`` and the
command line start fast):

- designs: ``load_design``, ``Design``, ``CertificateSpec``;
- the simulator: ``ClosedLoop``, ``Simulator``, ``SimResult``, ``TimeSeries``;
- certificates: ``certify``, ``Certificate``;
- campaigns: ``load_campaign``, ``run_campaign``, ``load_results``, ``summary_table``, ``Store``;
- errors: ``GainbenchError``, ``ConfigError``.

The layers are ``gainbench.sim``, ``gainbench.design``, ``gainbench.optimize`` and
``gainbench.reports`` (each imports only the ones before it; each says in its docstring what its
modules offer). ``gainbench.cli`` is the command line (``gainbench``, ``python -m gainbench``),
a thin shell over them, and ``gainbench.progress`` its live progress display.
"""
from __future__ import annotations

from importlib import import_module

from .sim.version import GAINBENCH_VERSION as __version__

_EXPORTS = {
    "load_design": "gainbench.design.files",
    "Design": "gainbench.design.files",
    "CertificateSpec": "gainbench.design.files",
    "ClosedLoop": "gainbench.sim.closed_loop",
    "Simulator": "gainbench.sim.simulator",
    "SimResult": "gainbench.sim.simulator",
    "TimeSeries": "gainbench.sim.simulator",
    "certify": "gainbench.design.certificate",
    "Certificate": "gainbench.design.certificate",
    "load_campaign": "gainbench.optimize.spec",
    "run_campaign": "gainbench.optimize.campaign",
    "load_results": "gainbench.optimize.results",
    "summary_table": "gainbench.optimize.results",
    "Store": "gainbench.optimize.store",
    "GainbenchError": "gainbench.sim.errors",
    "ConfigError": "gainbench.sim.errors",
}

__all__ = ["__version__", "load_design", "Design", "CertificateSpec", "ClosedLoop", "Simulator", "SimResult",
           "TimeSeries", "certify", "Certificate", "load_campaign", "run_campaign", "load_results", "summary_table",
           "Store", "GainbenchError", "ConfigError"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gainbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
