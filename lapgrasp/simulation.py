"""The fixed-step closed-loop simulator.

The plant is the robot's rigid-body dynamics plus the URDF's joint losses,

    M(q) a + C(q, v) v + g(q) = u + d + tau_passive(v),

advanced by Pinocchio's ABA at a fixed step ``dt`` with semi-implicit
(symplectic) Euler or classical RK4. The controller either runs in
continuous time (``control_dt=None``: it is evaluated at every integrator
stage and its internal state, the integral or the observer's, is part of the
integrated state, as in the paper's analysis) or as a sampled controller at
``control_dt``, a multiple of ``dt``, whose command is held between samples
(zero-order hold) and whose internal state advances by forward Euler. ``d`` is
a joint torque given in time, or a force at a frame of the tool mapped through
``J(q)^T`` at every stage (:class:`lapgrasp.disturbances.ToolForce`). Runs are
deterministic.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import limits, loop
from .codegen import inertial_parameters
from .controllers import Controller
from .disturbances import Disturbance, NoDisturbance
from .exceptions import ReferenceSpecError, SimulationDiverged, SimulationError
from .loop import LoopOptions
from .model import FRICTION_VELOCITY_SCALE, Robot
from .references import Reference, Sinusoid
from .results import DEFAULT_BAND, SimulationResult

if TYPE_CHECKING:  # pragma: no cover
    from .parameters import Payload
    from .scenarios import Scenario


def step_count(duration: float, dt: float, columns: int = 16) -> int:
    """Plant steps in ``duration``, refused beyond :func:`lapgrasp.limits.check_steps` before any allocation."""
    if not (np.isfinite(dt) and dt > 0):
        raise SimulationError(f"dt must be a positive number of seconds, got {dt}")
    if not (np.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration must be a positive number of seconds, got {duration}")
    limits.check_steps(duration / dt, columns)
    steps = int(round(duration / dt))
    if steps < 1 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise SimulationError(f"duration {duration} s is not a whole number of steps of dt = {dt} s")
    return steps


def control_ratio(control_dt: float | None, dt: float) -> int:
    """Plant steps per control period (0: continuous-time control), or a :class:`SimulationError` unless
    ``control_dt`` is a whole multiple of ``dt``."""
    if control_dt is None:
        return 0
    ratio = int(round(control_dt / dt))
    if not np.isfinite(control_dt) or ratio < 1 or abs(ratio * dt - control_dt) > 1e-9 * control_dt:
        raise SimulationError(f"control_dt = {control_dt} s must be a whole multiple of dt = {dt} s")
    return ratio


#: Where a run starts when no ``q0``/``v0`` is given: ``"rest"`` (q = 0, v = 0, as python-control's initial
#: state and a scenario without ``[initial]``) or ``"reference"`` (the reference's q and v at t = 0).
STARTS = ("rest", "reference")
#: The default start, stated once: :func:`simulate`, :func:`lapgrasp.batch.simulate_batch` and scenarios.
DEFAULT_START = "rest"


def start_state(start: str, reference_q: np.ndarray, reference_v: np.ndarray,
                  q0: np.ndarray | None = None, v0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(q0, v0)``: as given, else at rest (zeros) or on the reference (``reference_q``, ``reference_v``), by
    ``start``; each of the same leading shape as the reference's values."""
    if start not in STARTS:
        raise SimulationError(f"start {start!r} is unknown; choose one of {', '.join(STARTS)}")
    on = start == "reference"
    q = (reference_q if on else np.zeros_like(reference_q)) if q0 is None else q0
    v = (reference_v if on else np.zeros_like(reference_v)) if v0 is None else v0
    return q, v


def default_tip_frame(robot: Robot) -> str:
    """``tip`` if the robot has such a frame, else its last frame."""
    return "tip" if robot.model.existFrame("tip") else robot.model.frames[len(robot.model.frames) - 1].name


def simulate(
    robot: Robot | Scenario,
    controller: Controller | None = None,
    reference: Reference | None = None,
    disturbance: Disturbance | None = None,
    duration: float = 10.0,
    dt: float = 1e-3,
    *,
    integrator: str = "rk4",
    control_dt: float | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    start: str = DEFAULT_START,
    tip_frame: str | None = None,
    info: dict[str, Any] | None = None,
    backend: str = "compiled",
    payload: Payload | None = None,
) -> SimulationResult:
    """Run the closed loop and return its :class:`SimulationResult`.

    ``simulate(scenario)`` runs a :class:`lapgrasp.scenarios.Scenario`.

    Args:
        robot: The plant.
        controller: The controller (its own model may differ from the plant's).
        reference: The desired trajectory q_d(t).
        disturbance: The torque d(t) on the plant; default none.
        duration: Simulated time [s], a whole number of steps.
        dt: Plant step [s].
        integrator: ``"rk4"`` or ``"euler"`` (semi-implicit).
        control_dt: Period [s] of a sampled controller (a multiple of ``dt``);
            ``None`` for a continuous-time controller.
        q0, v0: Initial state; default by ``start``.
        start: Without ``q0``/``v0``: ``"rest"`` (default, :data:`DEFAULT_START`: q = 0, v = 0, as
            python-control and scenario files start) or ``"reference"`` (the reference's q and v at t = 0).
        tip_frame: Frame whose position is recorded; default :func:`default_tip_frame`.
        info: Extra entries for ``result.info``.
        backend: The one loop of :mod:`lapgrasp.loop` on ``"compiled"`` (default:
            numba on dynamics generated from the Pinocchio model) or
            ``"reference"`` (Pinocchio every step, the executable definition);
            they agree to 1e-12 (``tests/test_loop.py``).
        payload: A :class:`lapgrasp.parameters.Payload` the plant grasps at ``payload.t0`` (rounded to the
            sample grid): the plant's model changes then, the controller's does not.

    Raises:
        SimulationError: inconsistent arguments, before any step is taken.
        LoopError: an unknown integrator or back-end (:class:`lapgrasp.loop.LoopOptions`), as on every path.
        SimulationDiverged: the state became non-finite (carries the partial result).
    """
    if controller is None and hasattr(robot, "build"):
        return robot.run()  # a Scenario
    if not isinstance(robot, Robot) or controller is None or reference is None:
        raise SimulationError("simulate() needs (robot, controller, reference, ...) or a Scenario")
    disturbance = disturbance or NoDisturbance()
    n = robot.nv
    steps = step_count(duration, dt, columns=9 * n + controller.nz)
    ratio = control_ratio(control_dt, dt)
    tool_frame = disturbance.frame
    options = LoopOptions(integrator=integrator, ratio=ratio, saturate=controller.limit is not None,
                          anti_windup=controller.anti_windup, feedforward=controller.feedforward,
                          tool_force=tool_frame is not None, lossy=robot.lossy,
                          backend=backend).validate(controller.law_file)
    if controller.robot.joint_names != robot.joint_names:
        raise SimulationError(f"the controller is for joints {controller.robot.joint_names}; "
                              f"the plant has {robot.joint_names}")
    try:
        reference = reference.for_joints(robot.nq)  # a scalar Sinusoid(amplitude=0.3) moves every joint
    except ReferenceSpecError as e:
        raise SimulationError(str(e)) from e
    if robot.nq != robot.nv:
        raise SimulationError(f"joints with nq != nv (continuous or free joints) are not simulated yet: "
                              f"nq={robot.nq}, nv={robot.nv}")
    disturbance.check_size(n)
    if disturbance.frame is not None:
        robot.frame_id(disturbance.frame)
    if controller.feedforward and not disturbance.measurable:
        raise SimulationError("the controller feeds the disturbance forward, but it is not measurable; "
                              "declare it measurable or set feedforward=False")
    frame = tip_frame or getattr(controller, "tip_frame", None) or default_tip_frame(robot)
    robot.frame_id(frame)
    if controller.task_frames and frame != controller.tip_frame:
        raise SimulationError(f"a task-space run records its task's tip, frame {controller.tip_frame!r} (its "
                              f"tip_ref is that frame's path); tip_frame={frame!r} is another: drop tip_frame")
    p_theta = inertial_parameters(robot.model)
    p_payload, k_payload = p_theta, None
    if payload is not None:
        p_payload = payload.theta_with(robot.model)
        k_payload = int(round(payload.t0 / dt))
        if k_payload > steps:
            raise SimulationError(f"the payload is grasped at t0 = {payload.t0:g} s, after the run ends "
                                  f"({steps * dt:g} s); lower t0 or lengthen the run")

    t = np.arange(steps + 1) * dt
    # a sinusoid is evaluated in the loop, and recorded there; any other reference is sampled here
    sinusoid = type(reference) is Sinusoid
    grid = reference(t[:1]) if sinusoid else reference(t)
    q, v = start_state(start, np.asarray(grid[0][0], float), np.asarray(grid[1][0], float), q0, v0)
    q = robot.check_configuration(q, "q0" if q0 is not None else f"q0 (start = {start!r})")
    v = np.array(v, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise SimulationError(f"v0 must be {n} finite numbers, got {v}")

    rk4 = integrator == "rk4"
    # a tool force enters as F(t); the loop maps it through J(q)^T at every stage
    inputs = disturbance.forces if tool_frame is not None else (lambda times: disturbance.torques(times, n))
    d = np.asarray(inputs(t), float)
    ref_mid = np.zeros((1, 3 * n))
    dist_mid = np.zeros((1, d.shape[1]))
    if rk4:
        t_mid = t[:-1] + dt / 2
        dist_mid = np.asarray(inputs(t_mid), float)
        if not sinusoid:
            ref_mid = np.hstack(reference(t_mid))
    meas = np.zeros((1, n))
    if controller.feedforward:
        if disturbance.sensor is not None:
            disturbance.sensor.reset()
        meas = np.array([disturbance.measure(float(tk), n) for tk in t])

    tool_id = robot.frame_id(tool_frame) if tool_frame is not None else 0
    task = loop.law_module(controller.law_file).USES_TASK
    tref = tref_mid = None
    if task:  # a task-space law's reference, sampled as the joint reference is
        tref = controller.task_reference(t)
        tref_mid = controller.task_reference(t[:-1] + dt / 2) if rk4 else np.zeros((1, 9))
    controller.reset(q, v)
    nz = controller.nz
    bound = loop.bind(controller.model, robot.model, tool_id, backend, controller.task_frames)
    one = np.ones(1)
    shared = loop.Shared(
        p_theta=p_theta, nz=nz, steps=steps, dt=dt, basis=controller.basis, k_payload=k_payload,
        ref=np.zeros((1, 3 * n)) if sinusoid else np.hstack(grid), ref_mid=ref_mid, dist=d, dist_mid=dist_mid,
        meas=meas, sinusoid=sinusoid, phase=reference.phase if sinusoid else None,
        offset=reference.offset if sinusoid else None,
        damping=np.asarray(robot.model.damping),
        friction=np.asarray(robot.model.friction), inv_eps=1.0 / FRICTION_VELOCITY_SCALE,
        band=DEFAULT_BAND, k_settle=int(np.ceil(0.75 * steps - 1e-9)), tref=tref, tref_mid=tref_mid)
    points = loop.Points(
        x0=np.concatenate([q, v, controller.z])[None], kp=controller.gains.kp[None],
        kd=controller.gains.kd[None], ki=controller.gains.ki[None],
        ko=controller.ko[None], kb=controller.kb[None], lp=controller.law_parameters[None], p_payload=p_payload[None],
        lim=(controller.limit if controller.limit is not None else np.full(n, np.inf))[None],
        dscale=one, c_theta=inertial_parameters(controller.model)[None],
        amp=(reference.amplitude if sinusoid else np.zeros(n))[None],
        omega=(reference.omega if sinusoid else np.zeros(n))[None])
    records, met, counts = loop.run(bound, controller.law_file, options, shared, points, record=True)
    # the result ends before the first non-finite sample, as the loop's metrics saw it
    nonfinite = int(met[0, loop.core.MET_NONFINITE])
    good = nonfinite if nonfinite >= 0 else int(counts[0])
    rec = records[0, :good]
    Q, V, A, U = (rec[:, i * n:(i + 1) * n] for i in range(4))
    Z = rec[:, 4 * n:4 * n + nz]
    d = rec[:, 4 * n + nz:5 * n + nz]  # the joint torque the plant felt
    q_ref, v_ref, a_ref, u_ff = (rec[:, (5 + i) * n + nz:(6 + i) * n + nz] for i in range(4))
    limit = controller.limit
    saturated = (np.abs(U) >= limit * (1 - 1e-12)) if limit is not None else np.zeros((good, n), bool)
    meta = {
        "robot": robot.description.source,
        "robot_args": dict(robot.description.args),
        "q_locked": robot.q_locked.tolist(),
        "joints": robot.joint_names,
        "controller": controller.describe(),
        "integrator": integrator,
        "control_dt": control_dt,
        "tip_frame": frame,
        "disturbance_bound": disturbance.bound(n),
        "disturbance_frame": tool_frame,
        "payload": None if payload is None else {"mass": payload.mass, "com": list(payload.com),
                                                 "inertia": [[float(x) for x in r] for r in payload.inertia],
                                                 "frame": payload.frame, "t0": k_payload * dt},
    } | dict(info or {})
    rcm = getattr(controller, "rcm", None) if task else None
    measured = rec[:, 9 * n + nz:9 * n + nz + loop.core.TASK_RECORD] if task else None
    if task:  # the tip's reference is the task path; the loop measured the tip and the RCM error on the plant
        meta["task_space"] = True
        if rcm is not None:
            meta["rcm"] = rcm.tolist()
    message = "" if good == steps + 1 else (f"the state became non-finite, or beyond {loop.core.DIVERGED_STATE:g}, "
                                            f"after t = {t[max(good - 1, 0)]:.6g} s")
    result = SimulationResult(
        t=t[:good], q=Q, v=V, a=A, tau=U, q_ref=q_ref, v_ref=v_ref, a_ref=a_ref, error=q_ref - Q, disturbance=d, z=Z,
        saturated=saturated, joint_names=robot.joint_names, dt=dt, info=meta, completed=not message,
        message=message, robot=robot, controller_robot=controller.robot, effort_limit=controller.limit,
        rcm_error=measured[:, 3].copy() if rcm is not None else None, exact_tracking_torque=u_ff,
    )
    if task:  # cached_property's values: computed here, not on first use
        result.__dict__["tip_ref"] = tref[:good, :3]
        result.__dict__["tip"] = measured[:, :3].copy()
    if not result.completed:
        raise SimulationDiverged(
            f"simulation diverged: {result.message}; lower dt, use rk4, or check the gains "
            "(the partial result is in .result)", result)
    return result
