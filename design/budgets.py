"""The work budgets of a certificate: counts of cells and solver calls, never seconds.

A certificate is worth something only if a reviewer who runs the same file gets the same
result, so every refinement and search inside one is bounded by work, whatever the machine's
speed or load. These are the defaults of the ``[certificate]`` keys that set them
(``design.files.CertificateTable``) and of the functions that take them.
"""
from __future__ import annotations

MODEL_REFINE_CELLS = 2_000_000
"""Cells per refined model bound of Theorem 1 (``[certificate] refine_cells``): mu is loosened
once more than 1/2, 3/4, 7/8, ... of them are spent (``design.refine``). The UR5 example's m1
converges after 979 264 cells, so it needs a budget of twice that before its first loosening:
2 000 000 proves examples/ur5_linear.toml; the planar arms' bounds converge far inside it."""
SDP_SOLVES = 200
"""SDP solves of the ultimate bound at most (``[certificate] sdp_solves``): past them no new
lambda, box or stage is tried, and what was proved so far is the result."""

TRANSIENT_PIECE_STEPS = 1_000_000
"""Piece-steps of the validated transient at most (``design.transient``): one payload piece
advanced by one step counts one. The paper's nonlinear design enters with 256 pieces at h = 1 ms
after about 1.0e5; past the budget the pieces left are not proved."""

__all__ = ["MODEL_REFINE_CELLS", "SDP_SOLVES", "TRANSIENT_PIECE_STEPS"]
