"""The design layer: gain families, design files and the guarantees of a design (Theorem 1 and
the SDP bound).

It imports ``gainbench.sim`` and nothing above it. The package itself exports nothing
(``__all__`` is empty): import from its modules, each of which lists its public names in its own
``__all__``:

- ``families``: the parametrised gain families and their registry;
- ``files``: design files (robot, trajectory, scenario, controller) and ``load_design``;
- ``interval``: interval evaluation of CasADi functions over many boxes;
- ``affine``: affine-arithmetic enclosures of CasADi functions over many boxes;
- ``refine``: guaranteed extreme eigenvalues of a symmetric matrix function by branch and bound;
- ``bounds``: the bounds of model uncertainty and of the gains;
- ``certificate``: Theorem 1 as a certificate (``certify``);
- ``sdp``: the matrix conditions of Theorem 1 as semidefinite programs;
- ``ultimate``: the SDP ultimate bound of the tracking error.
"""

__all__: list[str] = []
