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

import math
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from . import limits, loop
from .analysis import continuous_stable, largest_stable_step, step_amplification
from .codegen import inertial_parameters
from .controllers.base import Controller
from .disturbances import ConstantDisturbance, Disturbance, NoDisturbance, ToolForce
from .exceptions import ReferenceSpecError, SimulationDiverged, SimulationError
from .loop import LoopOptions
from .model import FRICTION_VELOCITY_SCALE, Robot
from .plant import Component, RigidBody, plant_parameters, plant_slots, plant_state, plant_state_names
from .references import Reference, Sinusoid
from .results import DEFAULT_BAND, RunInfo, SimulationResult

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Sequence

    from ._typing import FloatArray
    from .parameters import Payload


def step_count(duration: float, dt: float, columns: int = 16) -> int:
    """Plant steps in ``duration``, refused beyond :func:`lapgrasp.limits.check_steps` before any allocation.

    Args:
        duration: Simulated time [s], a whole number of steps.
        dt: Plant step [s].
        columns: Floats recorded per step, for the memory estimate of the limit's message.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise SimulationError(f"dt must be a positive number of seconds, got {dt}")
    if not (np.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration must be a positive number of seconds, got {duration}")
    limits.check_steps(duration / dt, columns)
    steps = int(round(duration / dt))
    if steps < 1 or abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        raise SimulationError(f"duration {duration} s is not a whole number of steps of dt = {dt} s")
    return steps


def control_ratio(control_dt: float | None, dt: float, duration: float | None = None) -> int:
    """Plant steps per control period (0: continuous-time control).

    A period longer than the run (a control rate below ``1 / duration``) is refused: the controller would
    sample once, at t = 0, and hold that command to the end. Without ``duration``, a period longer than any
    run of ``dt`` that :func:`lapgrasp.limits.check_steps` allows is refused the same way, so a ratio always
    fits the loop's integers.

    Args:
        control_dt: Period [s] of a sampled controller, a whole multiple of ``dt``; ``None``: continuous time.
        dt: Plant step [s].
        duration: The run's length [s], if known.

    Raises:
        SimulationError: ``control_dt`` is not finite and positive, is longer than the run, or is not a whole
            multiple of ``dt``.
    """
    if control_dt is None:
        return 0
    if not (math.isfinite(control_dt) and control_dt > 0):
        raise SimulationError(f"control_dt = {control_dt} s (a control rate of {_rate(control_dt)} Hz) is not a "
                              "positive finite period; give a control rate in Hz, or none for continuous-time "
                              "control")
    if duration is not None and 0 < duration < math.inf and control_dt > duration * (1 + 1e-9):
        raise SimulationError(f"control_dt = {control_dt:g} s (a control rate of {_rate(control_dt)} Hz) is longer "
                              f"than the run's {duration:g} s, so the controller would never sample after t = 0; "
                              f"give a control rate of at least 1/duration = {1.0 / duration:g} Hz")
    longest = limits.get("max_steps")
    if control_dt / dt > longest:
        raise SimulationError(f"control_dt = {control_dt:g} s (a control rate of {_rate(control_dt)} Hz) is longer "
                              f"than any run of dt = {dt:g} s ({longest:,} steps), so the controller would never "
                              "sample after t = 0; give a control rate of at least 1/duration")
    ratio = int(round(control_dt / dt))
    if ratio < 1 or abs(ratio * dt - control_dt) > 1e-9 * control_dt:
        raise SimulationError(f"control_dt = {control_dt} s must be a whole multiple of dt = {dt} s")
    return ratio


def _rate(control_dt: float) -> str:
    """``1 / control_dt`` [Hz] for a message (``inf`` for a period of 0)."""
    return f"{1.0 / control_dt:g}" if control_dt != 0 else "inf"


#: Where a run starts when no ``q0``/``v0`` is given: ``"rest"`` (q = 0, v = 0, as python-control's initial
#: state and a scenario without ``[initial]``) or ``"reference"`` (the reference's q and v at t = 0).
STARTS = ("rest", "reference")
#: The default start, stated once: :func:`simulate`, :func:`lapgrasp.batch.simulate_batch` and scenarios.
DEFAULT_START = "rest"


def start_state(start: str, reference_q: np.ndarray, reference_v: np.ndarray,
                  q0: np.ndarray | None = None, v0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(q0, v0)``: as given, else at rest (zeros) or on the reference, by ``start``.

    Args:
        start: ``"rest"`` or ``"reference"`` (:data:`STARTS`).
        reference_q: The reference's position at t = 0 [rad], ``(n,)`` or one row per point.
        reference_v: The reference's velocity at t = 0 [rad/s], of the same shape.
        q0: The initial position given, if any; each of the same leading shape as the reference's values.
        v0: The initial velocity given, if any.
    """
    if start not in STARTS:
        raise SimulationError(f"start {start!r} is unknown; choose one of {', '.join(STARTS)}")
    on = start == "reference"
    q = (reference_q if on else np.zeros_like(reference_q)) if q0 is None else q0
    v = (reference_v if on else np.zeros_like(reference_v)) if v0 is None else v0
    return q, v


def default_tip_frame(robot: Robot) -> str:
    """``tip`` if the robot has such a frame, else its last frame.

    Args:
        robot: The plant.
    """
    return "tip" if robot.model.existFrame("tip") else robot.model.frames[len(robot.model.frames) - 1].name


def simulate(
    robot: Robot,
    controller: Controller,
    reference: Reference,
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
    components: Sequence[Component] = (),
) -> SimulationResult:
    """Run the closed loop and return its :class:`SimulationResult`.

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
        q0: Initial position [rad]; default by ``start``.
        v0: Initial velocity [rad/s]; default by ``start``.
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
        components: The plant's components beside its rigid body (:mod:`lapgrasp.plant`), whose joint losses
            (:class:`~lapgrasp.plant.RigidBody`) are the URDF's; their states are ``result.plant_state``.

    Raises:
        SimulationError: inconsistent arguments, before any step is taken.
        LoopError: an unknown integrator or back-end (:class:`lapgrasp.loop.LoopOptions`), as on every path.
        SimulationDiverged: the state became non-finite (carries the partial result).
    """
    if not isinstance(robot, Robot):
        raise SimulationError(f"simulate() takes a Robot, got {type(robot).__name__} (a scenario runs with its "
                              "run())")
    disturbance = disturbance or NoDisturbance()
    n = robot.nv
    plant = plant_of(robot, components)
    nx = len(plant_state_names(plant))
    steps = step_count(duration, dt, columns=loop.record_width(n, controller.nz, task=bool(controller.task_frames),
                                                               nx=nx))
    ratio = control_ratio(control_dt, dt, duration)
    tool_frame = disturbance.frame
    options = LoopOptions(integrator=integrator, ratio=ratio, saturate=controller.limit is not None,
                          anti_windup=controller.anti_windup, feedforward=controller.feedforward,
                          tool_force=tool_frame is not None, backend=backend).validate(controller.law_file)
    reference = _check_plant(robot, controller, reference, disturbance)
    check_step(controller, dt, integrator, control_dt if ratio > 0 else None)
    frame = _recorded_frame(robot, controller, tip_frame)
    p_theta = plant_theta(plant, robot)
    p_payload, k_payload = _payload_parameters(payload, robot, p_theta, dt, steps)

    t = np.arange(steps + 1, dtype=float) * dt
    # a sinusoid is evaluated in the loop, and recorded there; any other reference is sampled here
    sine = reference if type(reference) is Sinusoid else None
    grid = reference(t[:1]) if sine is not None else reference(t)
    q, v = start_state(start, np.asarray(grid[0][0], float), np.asarray(grid[1][0], float), q0, v0)
    q = robot.check_configuration(q, "q0" if q0 is not None else f"q0 (start = {start!r})")
    v = np.array(v, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise SimulationError(f"v0 must be {n} finite numbers, got {v}")

    t_mid = t[:-1] + dt / 2 if integrator == "rk4" else None
    d, dist_mid, meas = disturbance_samples(disturbance, n, t, t_mid, feedforward=controller.feedforward)
    ref_mid = np.hstack(reference(t_mid)) if t_mid is not None and sine is None else np.zeros((1, 3 * n))
    tool_id = robot.frame_id(tool_frame) if tool_frame is not None else 0
    tref, tref_mid = task_samples(controller, t, t_mid)
    controller.reset(q, v)
    nz = controller.nz
    bound = loop.bind(controller.model, robot.model, tool_id, backend, controller.task_frames)
    shared = loop.Shared(
        p_theta=p_theta, plant=plant_slots(plant), nz=nz, steps=steps, dt=dt, basis=controller.basis,
        k_payload=k_payload,
        ref=np.zeros((1, 3 * n)) if sine is not None else np.hstack(grid), ref_mid=ref_mid, dist=d,
        dist_mid=dist_mid, meas=meas, sinusoid=sine is not None,
        phase=np.asarray(sine.phase) if sine is not None else None,
        offset=np.asarray(sine.offset) if sine is not None else None, inv_eps=1.0 / FRICTION_VELOCITY_SCALE,
        band=DEFAULT_BAND, k_settle=int(np.ceil(0.75 * steps - 1e-9)), tref=tref, tref_mid=tref_mid)
    points = loop.Points(
        **law_points([controller], q[None], v[None], [plant]), p_payload=p_payload[None],
        lim=(controller.limit if controller.limit is not None else np.full(n, np.inf))[None], dscale=np.ones(1),
        amp=np.asarray(sine.amplitude if sine is not None else np.zeros(n))[None],
        omega=np.asarray(sine.omega if sine is not None else np.zeros(n))[None])
    records, met, counts = loop.run(bound, controller.law_file, options, shared, points, record=True)
    assert records is not None  # recorded: record=True
    # the result ends before the first non-finite sample, as the loop's metrics saw it
    nonfinite = int(met[0, loop.core.MET_NONFINITE])
    good = nonfinite if nonfinite >= 0 else int(counts[0])
    rec = records[0, :good]
    lay = loop.record_layout(n, nz, task=tref is not None, nx=nx)  # the record's fields (lapgrasp.loop.layout)
    Q, V, A, U, Z = (rec[:, lay[name]] for name in ("q", "v", "a", "u", "z"))
    d = rec[:, lay["d"]]  # the joint torque the plant felt
    q_ref, v_ref, a_ref, u_ff = (rec[:, lay[name]] for name in ("q_ref", "v_ref", "a_ref", "u_ff"))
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
        "payload": _payload_table(payload, k_payload, dt),
    }
    if components:
        meta["plant"] = [c.describe() for c in plant[1:]]
    k_event, event = rejection_event(disturbance, k_payload, t)
    if event is not None:  # what the rejection time counts from (SimulationResult.metrics)
        meta |= {"event": event, "event_time": float(t[k_event])}
    meta |= dict(info or {})
    task = tref is not None
    rcm = getattr(controller, "rcm", None) if task else None
    if task:  # the tip's reference is the task path; the loop measured the tip and the RCM error on the plant
        meta["task_space"] = True
        if rcm is not None:
            meta["rcm"] = rcm.tolist()
    diverged = good < steps + 1 or met[0, loop.core.MET_DIVERGED] >= 0  # the loop checks every sample, the last too
    message = "" if not diverged else (f"the state became non-finite, or beyond {loop.core.DIVERGED_STATE:g}, "
                                            f"after t = {t[max(good - 1, 0)]:.6g} s")
    result = SimulationResult(
        t=t[:good], q=Q, v=V, a=A, tau=U, q_ref=q_ref, v_ref=v_ref, a_ref=a_ref, error=q_ref - Q, disturbance=d, z=Z,
        saturated=saturated, joint_names=robot.joint_names, dt=dt, info=RunInfo.of(meta), completed=not message,
        message=message, robot=robot, controller_robot=controller.robot, effort_limit=controller.limit,
        rcm_error=rec[:, lay["rcm_error"]][:, 0].copy() if rcm is not None else None, exact_tracking_torque=u_ff,
        plant_state=rec[:, lay["x"]].copy(), plant_state_names=plant_state_names(plant),
    )
    if tref is not None:  # a task-space run: cached_property's values, computed here, not on first use
        result.__dict__["tip_ref"] = tref[:good, :3]
        result.__dict__["tip"] = rec[:, lay["tip"]].copy()
    if not result.completed:
        raise SimulationDiverged(
            f"simulation diverged: {result.message}; lower dt, use rk4, or check the gains "
            "(the partial result is in .result)", result)
    return result


def check_step(controller: Controller, dt: float, integrator: str, control_dt: float | None = None) -> None:
    """Refuse a step that makes the controller's nominal error loops unstable, before any work.

    For each loop the law closes (:meth:`lapgrasp.controllers.Controller.error_loops`)
    that is stable in continuous time, a step is refused when one step of it, as
    the loop takes it (:func:`lapgrasp.analysis.step_amplification`), amplifies
    the error: ``dt`` with the integrator, or a sampled controller's period
    with its command held. The rule, for a pole ``p`` of the loop: semi-implicit
    Euler needs about ``|p| dt < 2`` on an undamped mode (and ``< 2`` on a real
    pole), RK4 ``|p| dt < 2.83`` on the imaginary axis and ``< 2.79`` on the real
    axis; the exact bound of each loop is computed, not these.

    Args:
        controller: The controller.
        dt: The plant's step [s].
        integrator: ``"euler"`` or ``"rk4"``.
        control_dt: A sampled controller's period [s]; ``None``: continuous.

    Raises:
        SimulationError: the step, or the control period, is too coarse for a loop, with the largest that is not.
    """
    held = control_dt is not None
    h = control_dt if control_dt is not None else dt
    what = f"control_dt = {h:g} s (a held command)" if held else f"dt = {h:g} s ({integrator})"
    for error_loop in controller.error_loops():
        if not continuous_stable(error_loop):
            continue  # unstable whatever the step: the gains' verdict (Routh-Hurwitz), not the step's
        growth = step_amplification(error_loop, h, integrator, held=held)
        if growth > 1 + 1e-9:
            limit = largest_stable_step(error_loop, integrator, held=held)
            poles = ", ".join(f"{p:.3g}" for p in sorted(error_loop.poles(), key=abs))
            raise SimulationError(
                f"{what} is too coarse for the gains: one step multiplies the error of {error_loop.label} (poles "
                f"{poles} 1/s) by up to {growth:.3g}, so the run would diverge; take "
                f"{'control_dt' if held else 'dt'} <= {limit:.3g} s")


def disturbance_samples(disturbance: Disturbance, n: int, t: FloatArray, t_mid: FloatArray | None, *,
                        feedforward: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """What the loop reads of a disturbance: its values at ``t`` and ``t_mid``, and what a sensor measured.

    A tool force enters as F(t) [N], ``(T, 3)``: the loop maps it through J(q)^T at every stage. Any other
    disturbance enters as its joint torque d(t) [N m], ``(T, n)``.

    Args:
        disturbance: The disturbance; a tool force is one with a ``frame``.
        n: The plant's velocity coordinates.
        t: The sample times [s].
        t_mid: The midpoints of the steps [s] (RK4); ``None``: not sampled.
        feedforward: Also read the sensor at ``t`` (reset first) for the controller's feed-forward.

    Returns:
        ``(dist, dist_mid, meas)``; ``dist_mid`` and ``meas`` are one row of zeros where not sampled.
    """
    def inputs(times: FloatArray) -> FloatArray:
        if disturbance.frame is not None:  # a disturbance with a frame is a tool force
            return np.asarray(cast(ToolForce, disturbance).forces(times), float)
        return np.asarray(disturbance.torques(times, n), float)

    dist = inputs(t)
    dist_mid = inputs(t_mid) if t_mid is not None else np.zeros((1, dist.shape[1]))
    meas = np.zeros((1, n))
    if feedforward:
        if disturbance.sensor is not None:
            disturbance.sensor.reset()
        meas = np.array([disturbance.measure(float(tk), n) for tk in t])
    return dist, dist_mid, meas


def rejection_event(disturbance: Disturbance, k_payload: int | None, t: FloatArray) -> tuple[int, str | None]:
    """The sample the rejection time counts from and what happens at it: the run's last event.

    The events are a step disturbance's onset (its ``t0``: the first sample at or after it, where its samples
    switch on) and a payload's grasp (sample ``k_payload``). None, or one at the start or after the end of the
    run, is ``(0, None)``: the rejection time counts from the start. Two at the same sample are named together.

    Args:
        disturbance: The run's disturbance.
        k_payload: The sample the plant grasps its payload at (``None``: no payload).
        t: The run's sample times [s].
    """
    events: list[tuple[int, str]] = []
    if isinstance(disturbance, ConstantDisturbance):  # a constant one is on from -inf, a step from its t0
        onset = disturbance._t_on()
        if math.isfinite(onset):
            events.append((int(np.searchsorted(t, onset, side="left")), "disturbance onset"))
    if k_payload is not None:
        events.append((int(k_payload), "payload grasp"))
    events = [(k, what) for k, what in events if 0 < k < t.size]
    if not events:
        return 0, None
    k = max(k for k, _ in events)
    return k, " and ".join(what for j, what in events if j == k)


def _check_plant(robot: Robot, controller: Controller, reference: Reference, disturbance: Disturbance) -> Reference:
    """Refuse a controller, reference or disturbance that does not fit ``robot``; the reference for its joints."""
    n = robot.nv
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
    return reference


def _recorded_frame(robot: Robot, controller: Controller, tip_frame: str | None) -> str:
    """The frame whose position a run records: ``tip_frame``, else the controller's tip, else the default."""
    own = getattr(controller, "tip_frame", None)  # a task-space law's tip
    frame: str = tip_frame or own or default_tip_frame(robot)
    robot.frame_id(frame)
    if controller.task_frames and frame != own:
        raise SimulationError(f"a task-space run records its task's tip, frame {own!r} (its "
                              f"tip_ref is that frame's path); tip_frame={frame!r} is another: drop tip_frame")
    return frame


def _payload_parameters(payload: Payload | None, robot: Robot, p_theta: FloatArray, dt: float,
                        steps: int) -> tuple[FloatArray, int | None]:
    """The plant's parameters once it holds ``payload``, and the sample it grasps it at (``None``: never)."""
    if payload is None:
        return p_theta, None
    p_payload = p_theta + payload.parameters_in(robot.model)
    k_payload = int(round(payload.t0 / dt))
    if k_payload > steps:
        raise SimulationError(f"the payload is grasped at t0 = {payload.t0:g} s, after the run ends "
                              f"({steps * dt:g} s); lower t0 or lengthen the run")
    return p_payload, k_payload


def _payload_table(payload: Payload | None, k_payload: int | None, dt: float) -> dict[str, Any] | None:
    """The payload as a run's info records it, grasped at sample ``k_payload``."""
    if payload is None or k_payload is None:
        return None
    return {"mass": payload.mass, "com": list(payload.com), "inertia": [[float(x) for x in r] for r in payload.inertia],
            "frame": payload.frame, "t0": k_payload * dt}


def task_samples(controller: Controller, t: FloatArray,
                 t_mid: FloatArray | None) -> tuple[FloatArray | None, FloatArray | None]:
    """A task-space law's reference ``(x_d, v_d, a_d)`` at ``t`` and ``t_mid``; ``(None, None)`` for another law.

    Args:
        controller: The controller (:meth:`~lapgrasp.controllers.Controller.task_reference`).
        t: The sample times [s].
        t_mid: The steps' midpoints [s] (RK4), or ``None``.
    """
    tref = controller.task_reference(t)
    if tref is None:
        return None, None
    tref_mid = controller.task_reference(t_mid) if t_mid is not None else np.zeros((1, 9))
    return tref, tref_mid


def plant_of(robot: Robot, components: Sequence[Component]) -> tuple[Component, ...]:
    """The plant's components: the rigid body's joint losses (the URDF's), then ``components``, each checked.

    Args:
        robot: The plant.
        components: What the run adds to the rigid body (:mod:`lapgrasp.plant`).

    Raises:
        SimulationError: a component that is not one, or that does not fit the robot.
    """
    for c in components:
        if not isinstance(c, Component):
            raise SimulationError(f"components are plant components (lapgrasp.plant), got {type(c).__name__}")
    plant = tuple(c.resolve(robot.joint_names) for c in (RigidBody.of(robot), *components))
    loop.components.check_plant(plant_slots(plant))
    return plant


def plant_theta(plant: Sequence[Component], robot: Robot) -> FloatArray:
    """The plant model's parameters (:func:`lapgrasp.codegen.inertial_parameters`) as its components leave them.

    A transmission takes its joints' armature off (:meth:`lapgrasp.plant.Component.plant_theta`).

    Args:
        plant: The plant's components.
        robot: The plant.
    """
    theta = inertial_parameters(robot.model)
    for c in plant:
        theta = c.plant_theta(theta, robot.nv)
    return theta


def law_points(controllers: Sequence[Controller], q0: FloatArray, v0: FloatArray,
               plants: Sequence[Sequence[Component]]) -> dict[str, FloatArray]:
    """What the loop takes of each point, one row per controller: the one packing of a run and a batch.

    The law's gains, observer and back-calculation gains, its own parameters, its model's inertial parameters;
    the plant components' parameters; and the initial ``(q, v, z, x)``, ``z`` the law's
    :meth:`~lapgrasp.controllers.Controller.initial_state` at ``(q0, v0)`` and ``x`` the components'.

    Args:
        controllers: The points' controllers (of one law).
        q0: The initial position per point [rad], ``(N, n)``.
        v0: The initial velocity per point [rad/s], ``(N, n)``.
        plants: The points' plant components, one sequence per point (of the same files).
    """
    rows: dict[str, list[FloatArray]] = {k: [] for k in ("x0", "kp", "kd", "ki", "ko", "kb", "lp", "c_theta", "pp")}
    thetas: dict[int, FloatArray] = {}
    parameters: dict[int, FloatArray] = {}  # the points share a plant unless a batch varies one of its keys
    for c, q, v, plant in zip(controllers, q0, v0, plants, strict=True):
        if id(plant) not in parameters:
            parameters[id(plant)] = plant_parameters(plant)
        x = plant_state(plant, q, v) if any(comp.state_names for comp in plant) else ()
        rows["x0"].append(np.concatenate([q, v, c.initial_state(q, v), x]))
        rows["pp"].append(parameters[id(plant)])
        rows["kp"].append(c.gains.kp)
        rows["kd"].append(c.gains.kd)
        rows["ki"].append(c.gains.ki)
        rows["ko"].append(c.ko)
        rows["kb"].append(c.kb)
        rows["lp"].append(c.law_parameters)
        if id(c.model) not in thetas:  # the points share a few models (one per model scale)
            thetas[id(c.model)] = inertial_parameters(c.model)
        rows["c_theta"].append(thetas[id(c.model)])
    return {key: np.array(value, dtype=float) for key, value in rows.items()}
