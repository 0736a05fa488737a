"""The simulation layer: robots, reference trajectories, scenarios and the compiled closed loop.

It imports numpy, casadi and scipy (and pydantic for the file tables), nothing of the other
layers. The package itself exports nothing (``__all__`` is empty): import from its modules, each
of which lists its public names in its own ``__all__``:

- ``errors``: the error types every layer raises (``GainbenchError``, ``ConfigError``, ...);
- ``version``: the installed gainbench's version, read once;
- ``schema``: the strict base model, the constrained number types, ValidationError as ConfigError;
- ``input_files``: reading an input file without blocking, at most a given size;
- ``config``: the robot, trajectory and scenario tables of a TOML file;
- ``robot``: planar serial arms described by data, and the paper's two-link arm;
- ``urdf_parse``: reading what dynamics needs from a URDF file;
- ``urdf``: serial arms described by URDF, and the built-in arms;
- ``mjcf``: serial arms described by MJCF, compiled by MuJoCo (the optional ``[mujoco]`` extra);
- ``chain``: rigid-body dynamics of a serial chain (composite-rigid-body, Newton-Euler);
- ``dynamics``: M(q), the Christoffel symbols, C(q, v) and g(q) of any robot type;
- ``linalg``: small symbolic linear solves that generate lean C;
- ``trajectory``: reference trajectories with exact derivatives;
- ``scenario``: horizon, step, initial state, payloads, limits, disturbance, sampling, noise;
- ``closed_loop``: model, feedforward and feedback law as CasADi functions, RK4 and the metrics;
- ``sampled``: the sampled-data closed loop (zero-order hold, delay, noise);
- ``cache_files``: the safety checks of the cache folder's files (owner, mode, no links, locks);
- ``compile``: C code generation, compilation and the on-disk cache;
- ``simulator``: the compiled simulator (a run, a batch, a time series) and its results;
- ``reference``: a plain numpy reference of the closed loop, for tests.
"""

__all__: list[str] = []
