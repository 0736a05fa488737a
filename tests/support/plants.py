"""Plants written independently of gainbench's CasADi model, and the loops that drive them.

The plants give the joint accelerations of an arm under a torque, each from its own oracle:

- ``PaperArm``: the paper's planar two-link arm (Section V) in closed form, the numpy model of
  benchmarks/plain_numpy/paper_loop.py (checked against the library in tests/sim/test_plain_model.py);
- ``PinocchioArm``: a URDF arm by Pinocchio's ABA, the payload a point mass added to the inertia of
  the body that carries its frame, the armature on ``model.armature``;
- ``MujocoArm``: an MJCF arm by MuJoCo (its mass matrix, armature included, and ``qfrc_bias``), the
  payload a body of its own welded to the payload link, the locked joints held at zero.

Each adds the scenario's plant friction and disturbance (``resisting``), as model (1) has them.
``continuous_run`` integrates a plant under a controller exactly as ``gainbench simulate`` does
for a continuous design (classic RK4 at ``scenario.dt``, the controller at every stage, the ISE
integrated by the same RK4); ``sampled_run`` as it does for a sampled design (the controller at
each sample, its torque held over the period's RK4 substeps, optionally one period late).
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from gainbench.sim.scenario import Scenario, plant_friction

__all__ = ["PAPER_LOOP", "Plant", "PaperArm", "PinocchioArm", "MujocoArm", "Run", "resisting", "pin_model", "pin_q",
           "sinusoid_reference", "continuous_run", "sampled_run", "pd_plus_pinocchio_run", "paper_loop_module"]

ROOT = Path(__file__).resolve().parents[2]
PAPER_LOOP = ROOT / "benchmarks" / "plain_numpy" / "paper_loop.py"

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
Control = Callable[..., tuple[int, np.ndarray]]  # (q, v, q_d, v_d, a_d) -> (status, tau)


class Plant(Protocol):
    """An arm's forward dynamics: q'' from the state and the applied torque at time t."""

    n: int

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q'' under the applied torque at (q, v).

        Parameters
        ----------
        t : float
            Time, s (for the disturbance).
        q, v : numpy.ndarray
            Joint positions (rad) and velocities (rad/s).
        u : numpy.ndarray
            Applied torque, N m.

        Returns
        -------
        numpy.ndarray
            Joint accelerations, rad/s^2.
        """


def paper_loop_module():
    """benchmarks/plain_numpy/paper_loop.py as a module (the closed-form arm and trajectory (58)).

    Returns
    -------
    module
        The loaded module.
    """
    spec = importlib.util.spec_from_file_location("plain_numpy_paper_loop", PAPER_LOOP)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def resisting(arm, scenario: Scenario) -> Callable[[float, np.ndarray], np.ndarray]:
    """The plant's friction and the scenario's disturbance at (t, v), in numpy: what model (1)
    subtracts from the applied torque besides C q' + g.

    Parameters
    ----------
    arm : RobotSpec
        The robot (its friction, unless the scenario overrides it).
    scenario : Scenario
        The scenario.

    Returns
    -------
    callable
        ``f(t, v) -> torque`` (N m).
    """
    friction, dist, n = plant_friction(arm, scenario), scenario.disturbance, arm.n

    def torque(t: float, v: np.ndarray) -> np.ndarray:
        out = np.zeros(n)
        if friction is not None:
            s = friction.smooth_velocity
            coulomb = np.tanh(v / s) if s > 0 else np.sign(v)
            out += np.asarray(friction.viscous, float) * v + np.asarray(friction.coulomb, float) * coulomb
        if dist is not None:
            out += np.asarray(dist.bias, float) + np.asarray(dist.amplitude, float) * np.sin(
                np.asarray(dist.frequency, float) * t + np.asarray(dist.phase, float))
        return out

    return torque


class PaperArm:
    """The paper's two-link arm in closed form, carrying ``payload`` kg at the tip of link 2."""

    n = 2

    def __init__(self, design, payload: float):
        robot = design.robot
        assert robot.name == "paper_two_link" and robot.armature is None, robot.name
        self._arm = paper_loop_module().arm
        self.payload = payload
        self._resist = resisting(robot, design.scenario)

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q'' = M^-1 (u - C q' - g - friction - disturbance).

        Parameters
        ----------
        t : float
            Time, s.
        q, v : numpy.ndarray
            Joint positions (rad) and velocities (rad/s).
        u : numpy.ndarray
            Applied torque, N m.

        Returns
        -------
        numpy.ndarray
            Joint accelerations, rad/s^2.
        """
        M, C, g = self._arm(q, v, self.payload)
        return np.linalg.solve(M, u - C @ v - g - self._resist(t, v))


def pin_model(pin, arm, path: Path, payload: float):
    """Pinocchio's fixed-base model of the arm's joints (the others locked at 0), its gravity, its
    armature (zero when the arm has none), and the payload as a point mass on the body of its link.

    Parameters
    ----------
    pin : module
        pinocchio.
    arm : RobotSpec
        The URDF arm as gainbench reads it.
    path : Path
        Its URDF file.
    payload : float
        The payload mass, kg.

    Returns
    -------
    pinocchio.Model
        The model.
    """
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(name) for name in model.names[1:] if name not in arm.joints]
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    assert tuple(model.names[1:]) == arm.joints
    model.gravity.linear = np.array(arm.gravity)
    if arm.payload is not None:
        frame = model.frames[model.getFrameId(arm.payload.link)]
        point = frame.placement.act(np.array(arm.payload.offset))
        mass = pin.Inertia(payload, point, np.zeros((3, 3)))
        model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + mass
    model.armature = np.zeros(arm.n) if arm.armature is None else np.array(arm.armature, float)
    return model


def pin_q(model, angles: np.ndarray) -> np.ndarray:
    """Joint angles as Pinocchio's configuration: a continuous joint is (cos, sin).

    Parameters
    ----------
    model : pinocchio.Model
        The model.
    angles : numpy.ndarray
        One angle per joint, rad.

    Returns
    -------
    numpy.ndarray
        The configuration (``model.nq`` entries).
    """
    q = np.zeros(model.nq)
    for joint in model.joints[1:]:
        if joint.nq == 1:
            q[joint.idx_q] = angles[joint.idx_v]
        else:
            q[joint.idx_q:joint.idx_q + 2] = np.cos(angles[joint.idx_v]), np.sin(angles[joint.idx_v])
    return q


class PinocchioArm:
    """A URDF arm by Pinocchio: ABA for the plant; crba, the Coriolis matrix and the gravity torque
    for a numpy feedforward."""

    def __init__(self, pin, design, path: Path, payload: float):
        self.pin, self.n = pin, design.robot.n
        self.model = pin_model(pin, design.robot, path, payload)
        self.data = self.model.createData()
        self._resist = resisting(design.robot, design.scenario)

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q'' by ABA under u minus the friction and the disturbance.

        Parameters
        ----------
        t : float
            Time, s.
        q, v : numpy.ndarray
            Joint positions (rad) and velocities (rad/s).
        u : numpy.ndarray
            Applied torque, N m.

        Returns
        -------
        numpy.ndarray
            Joint accelerations, rad/s^2.
        """
        return np.array(self.pin.aba(self.model, self.data, pin_q(self.model, q), v, u - self._resist(t, v)))

    def feedforward(self, q: np.ndarray, v: np.ndarray, v_d: np.ndarray, a_d: np.ndarray) -> np.ndarray:
        """M(q) a_d + C(q, v) v_d + g(q) (feedforward (9) when this is the nominal model).

        Parameters
        ----------
        q, v : numpy.ndarray
            Joint positions (rad) and velocities (rad/s).
        v_d, a_d : numpy.ndarray
            The reference's velocity and acceleration.

        Returns
        -------
        numpy.ndarray
            The torque, N m.
        """
        pin, model, data = self.pin, self.model, self.data
        pq = pin_q(model, q)
        M = pin.crba(model, data, pq)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        return M @ a_d + pin.computeCoriolisMatrix(model, data, pq, v) @ v_d + pin.computeGeneralizedGravity(
            model, data, pq)


class MujocoArm:
    """An MJCF arm by MuJoCo: q'' = M^-1 (u - qfrc_bias - friction - disturbance) on the arm's
    joints, the others (the locked fingers) at rest at zero; the payload a point mass in a body of
    its own fixed to the payload link."""

    def __init__(self, design, path: Path, payload: float):
        import mujoco

        arm = design.robot
        spec = mujoco.MjSpec.from_file(str(path))
        if arm.payload is not None and payload > 0:
            body = spec.body(arm.payload.link).add_body()
            body.name, body.pos = "gainbench_payload", list(arm.payload.offset)
            body.mass, body.ipos, body.inertia, body.explicitinertial = payload, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], True
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.n = arm.n
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in arm.joints]
        self._dofs = [int(self.model.jnt_dofadr[j]) for j in ids]
        self._qpos = [int(self.model.jnt_qposadr[j]) for j in ids]
        self._mass = np.zeros((self.model.nv, self.model.nv))
        self._resist = resisting(arm, design.scenario)
        self._mujoco = mujoco

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q'' from MuJoCo's mass matrix and bias forces at (q, v).

        Parameters
        ----------
        t : float
            Time, s.
        q, v : numpy.ndarray
            Joint positions (rad) and velocities (rad/s).
        u : numpy.ndarray
            Applied torque, N m.

        Returns
        -------
        numpy.ndarray
            Joint accelerations, rad/s^2.
        """
        mujoco, model, data = self._mujoco, self.model, self.data
        data.qpos[:], data.qvel[:] = 0.0, 0.0
        data.qpos[self._qpos], data.qvel[self._dofs] = q, v
        mujoco.mj_forward(model, data)
        try:
            mujoco.mj_fullM(model, data, self._mass)
        except TypeError:  # MuJoCo 3's signature
            mujoco.mj_fullM(model, self._mass, data.qM)
        M = self._mass[np.ix_(self._dofs, self._dofs)]
        return np.linalg.solve(M, u - data.qfrc_bias[self._dofs] - self._resist(t, v))


@dataclass(frozen=True)
class Run:
    """What a loop measured: the final state [q, q'], the ISE per joint (rad^2 s), the largest
    |tau_i| the controller returned at the steps (at the samples for a sampled loop), and the
    statuses it returned there."""

    final_state: np.ndarray
    ise: np.ndarray
    peak: np.ndarray
    statuses: tuple[int, ...]


def continuous_run(plant: Plant, control: Control, reference: Reference, x0: np.ndarray, h: float,
                   steps: int) -> Run:
    """``steps`` classic RK4 steps of h from x0, the controller at every stage, as ``gainbench
    simulate`` integrates a continuous design: step k spans [k h, (k + 1) h], its stages at k h,
    k h + h/2 (twice) and (k + 1) h, each with the reference at that time and the controller's
    torque at the stage's state; the ISE is integrated by the same RK4.

    Parameters
    ----------
    plant : Plant
        The arm.
    control : callable
        ``control(q, v, q_d, v_d, a_d) -> (status, tau)``.
    reference : callable
        ``reference(t) -> (q_d, v_d, a_d)``.
    x0 : numpy.ndarray
        [q, q'] at t = 0.
    h : float
        The step, s.
    steps : int
        Steps to take.

    Returns
    -------
    Run
        The final state, the ISE, the peak torques and the statuses at the steps' starts.
    """
    n = plant.n
    y = np.concatenate([x0, np.zeros(n)])
    peak, statuses = np.zeros(n), []

    def f(t, r, y):
        q, v = y[:n], y[n:2 * n]
        status, tau = control(q, v, *r)
        return np.concatenate([v, plant.acceleration(t, q, v, tau), (r[0] - q) ** 2]), status, tau

    t0 = 0.0
    r0 = reference(t0)
    for k in range(steps):
        t_mid, t1 = k * h + h / 2, (k + 1) * h
        r_mid, r1 = reference(t_mid), reference(t1)
        k1, status, tau = f(t0, r0, y)
        statuses.append(status)
        peak = np.maximum(peak, np.abs(tau))
        k2 = f(t_mid, r_mid, y + h / 2 * k1)[0]
        k3 = f(t_mid, r_mid, y + h / 2 * k2)[0]
        k4 = f(t1, r1, y + h * k3)[0]
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t0, r0 = t1, r1
    return Run(y[:2 * n], y[2 * n:], peak, tuple(statuses))


def sampled_run(plant: Plant, control: Control, reference: Reference, x0: np.ndarray, rate: float, substeps: int,
                periods: int, delay: bool) -> Run:
    """``periods`` control periods of a digital controller at ``rate`` Hz, as ``gainbench simulate``
    integrates a sampled design without noise: at t = k / rate the controller sees the state and
    the reference there; its torque (or, with ``delay``, the last period's, zero at first) is held
    over ``substeps`` RK4 steps of 1 / rate / substeps, whose ISE integrand takes the reference at
    each stage.

    Parameters
    ----------
    plant : Plant
        The arm.
    control : callable
        ``control(q, v, q_d, v_d, a_d) -> (status, tau)``.
    reference : callable
        ``reference(t) -> (q_d, v_d, a_d)``.
    x0 : numpy.ndarray
        [q, q'] at t = 0.
    rate : float
        Samples per second.
    substeps : int
        Plant steps per period.
    periods : int
        Periods to run.
    delay : bool
        Apply each torque one period late.

    Returns
    -------
    Run
        The final state, the ISE, the peak of the applied torques and the statuses at the samples.
    """
    n = plant.n
    Ts = 1.0 / rate
    h = 1.0 / rate / substeps
    y = np.concatenate([x0, np.zeros(n)])
    peak, statuses, held = np.zeros(n), [], np.zeros(n)

    def f(t, y, u):
        q, v = y[:n], y[n:2 * n]
        return np.concatenate([v, plant.acceleration(t, q, v, u), (reference(t)[0] - q) ** 2])

    for k in range(periods):
        t = k * Ts
        status, tau = control(y[:n], y[n:2 * n], *reference(t))
        statuses.append(status)
        u, held = (held, tau) if delay else (tau, tau)
        peak = np.maximum(peak, np.abs(u))
        for j in range(substeps):
            t_start, t_mid, t_end = t + j * h, t + (j * h + h / 2), t + (j + 1) * h
            k1 = f(t_start, y, u)
            k2 = f(t_mid, y + h / 2 * k1, u)
            k3 = f(t_mid, y + h / 2 * k2, u)
            k4 = f(t_end, y + h * k3, u)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return Run(y[:2 * n], y[2 * n:], peak, tuple(statuses))


def sinusoid_reference(trajectory) -> Reference:
    """q_d, q_d', q_d'' of a ``sinusoids`` trajectory of one term per joint, in numpy.

    Parameters
    ----------
    trajectory : Trajectory
        The design's trajectory (offset, amplitude, frequency, phase).

    Returns
    -------
    callable
        ``reference(t)``.
    """
    offset, amp, freq, phase = (np.array(x, float).ravel() for x in (trajectory.offset, trajectory.amplitude,
                                                                       trajectory.frequency, trajectory.phase))
    assert offset.shape == amp.shape, "one term per joint"

    def reference(t: float):
        c, s = np.cos(freq * t + phase), np.sin(freq * t + phase)
        return offset + amp * c, -amp * freq * s, -amp * freq**2 * c

    return reference


def pd_plus_pinocchio_run(pin, design, path: Path, horizon: float) -> np.ndarray:
    """A linear PD+ closed loop in numpy and Pinocchio alone: feedforward (9) from the nominal
    model (crba, computeCoriolisMatrix, computeGeneralizedGravity), K_p q~ + K_d q~', the plant by
    ABA with the actual payload and the plant's friction, armature in both models, classic RK4 at
    the scenario's step from [q0, 0].

    Parameters
    ----------
    pin : module
        pinocchio.
    design : Design
        A linear_pd design of a URDF arm with a sinusoids trajectory.
    path : Path
        Its URDF file.
    horizon : float
        Seconds to run.

    Returns
    -------
    numpy.ndarray
        The final state [q, q'].
    """
    sc, n = design.scenario, design.robot.n
    nominal = PinocchioArm(pin, design, path, sc.payload_nominal)
    actual = PinocchioArm(pin, design, path, sc.payload)
    kp, kd = np.split(np.asarray(design.theta, float), 2)

    def control(q, v, q_d, v_d, a_d):
        return 0, nominal.feedforward(q, v, v_d, a_d) + kp * (q_d - q) + kd * (v_d - v)

    x0 = np.concatenate([sc.q0, np.zeros(n)])
    run = continuous_run(actual, control, sinusoid_reference(design.trajectory), x0, sc.dt, round(horizon / sc.dt))
    return run.final_state
