"""The certificates of a design in every bounds mode a report shows, computed once.

A campaign stores them beside its exported best designs and its baselines (``Store.
set_design_certificates``), so that its report and ``gainbench compare`` read them instead of
certifying again; a reader without stored ones (an older store, a design file of its own)
computes them here, the same way.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

from ..design.certificate import Certificate, certify
from ..design.files import CertificateSpec, Design

__all__ = ["REPORT_MODES", "mode_certificates", "report_modes"]

REPORT_MODES = ("paper", "tight")
"""The bounds modes a report shows every design's Theorem 1 certificate in (beside the spec's own)."""


def report_modes(spec: CertificateSpec, modes: Sequence[str] = REPORT_MODES) -> tuple[str, ...]:
    """The spec's own bounds mode, then every other of ``modes``.

    Parameters
    ----------
    spec : CertificateSpec
        The [certificate] table certified against.
    modes : sequence of str
        The bounds modes shown beside the spec's own.

    Returns
    -------
    tuple of str
        Each mode once, the spec's first.
    """
    return tuple(dict.fromkeys((spec.mode, *modes)))


def mode_certificates(design: Design, spec: CertificateSpec, modes: Sequence[str] = REPORT_MODES,
                      primary: Certificate | None = None) -> tuple[tuple[str, dict], ...]:
    """Theorem 1 for one design in each of ``report_modes(spec, modes)``, the SDP ultimate bound
    in the spec's own mode only (about 2 s for the paper's arm).

    Parameters
    ----------
    design : Design
        The design certified.
    spec : CertificateSpec
        The [certificate] table; only its bounds mode changes from one certificate to the next.
    modes : sequence of str
        The bounds modes shown beside the spec's own.
    primary : Certificate, optional
        The certificate of the spec's own mode when it is already computed (``certify(design,
        spec)``, the SDP bound included): it is used instead of certifying again.

    Returns
    -------
    tuple of (str, dict)
        (bounds mode, ``Certificate.to_dict()``), the spec's own mode first.
    """
    out = []
    for mode in report_modes(spec, modes):
        if mode == spec.mode and primary is not None:
            cert = primary
        else:
            cert = certify(design, replace(spec, mode=mode), ultimate=mode == spec.mode)
        out.append((mode, cert.to_dict()))
    return tuple(out)
