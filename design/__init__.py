"""gainbench.design: gain families, design files, guaranteed bounds and the two certificates.

The modules, each with one job (import from them; this package re-exports nothing):

- ``families``: the gain families K_p(q~), K_d(q~, q~') and their registry;
- ``files``: design files (``load_design``, ``Design``, ``CertificateSpec``);
- ``interval``, ``affine``, ``refine``: interval and affine enclosures of CasADi functions, and
  the branch and bound that refines an extreme eigenvalue;
- ``affine_compiled``: ``affine``'s rules in one compiled C kernel, bit for bit, for the branch and bound;
- ``cell_test_compiled``: the branch and bound's cell test in compiled C (``refine``'s numpy one the reference);
- ``bound_types``: ``UncertaintySet``, ``Region``, ``ModelBounds``, ``GainBounds``;
- ``trajectory_bounds``: bounds of the reference's velocity and acceleration;
- ``model_bounds``: the model's constants in the paper and tight modes (``model_bounds``);
- ``bounding_models``: the axisymmetric bounding models of a URDF arm's last body;
- ``bounds_store``: the model bounds kept on disk beside the compiled simulators;
- ``budgets``: the certificate's work budgets (cells, SDP solves: counts, never seconds);
- ``gain_bounds``: bounds (16)-(18) of a family on the operating region;
- ``enclosures``: what Theorem 1 and the SDP share: gain hulls, the structure (15) test, the
  potential, k_star, the confinement radius;
- ``theorem``: Theorem 1's constants (27)-(57) and the (alpha, rho) search;
- ``certificate``: Theorem 1 as a certificate (``certify``, ``Certificate``, ``Requirement``);
- ``ultimate``: the SDP ultimate bound beside it (``ultimate_bound``, ``UltimateBound``);
- ``transient``: the validated transient that carries the initial state into the SDP's invariant set;
- ``sdp_direct``: the ultimate bound's SDPs solved straight by Clarabel on cvxpy's compiled map, bit for bit;
- ``describe``: the SDP ultimate bound in words, for the command line, notes and reports;
- ``sdp``: the SDP margin of a symmetric matrix;
- ``controller_c``: a design's controller as dependency-free C99 (``gb_reference``, ``gb_torque``);
- ``controller_manifest``: the manifest and ros2_control parameters that travel with it;
- ``controller_export``: ``gainbench export``, the folder of both (``export_controller``).
"""
__all__: list[str] = []
