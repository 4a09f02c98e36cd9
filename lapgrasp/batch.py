"""Many closed loops of one plant, run by the one loop (:mod:`lapgrasp.loop`) in one parallel region.

N simulations share a plant, a controller law and its options (integrator,
sampled control, saturation and anti-windup, feed-forward, a joint torque or a
tool force) and differ, point by point, in their gains, observer gain, effort
limits, disturbance magnitude, sinusoid amplitude and frequency, and model
error. Each point runs :func:`lapgrasp.loop.core.run`, the function a single
:func:`lapgrasp.simulate` runs, so a point equals its single simulation (to
the last bits of the sinusoid, which the batch evaluates in the loop).

Model error is a scale ``s`` of every inertial parameter of the controller's
model (masses, first moments, inertias and the armature, as
:meth:`lapgrasp.model.Robot.scaled` does): the compiled back-end takes each
point's parameters at run time, so one compiled loop serves every point.

Metrics are streamed as the run goes (:func:`lapgrasp.loop.core.metrics_sample`:
the trajectories of 10,000 points would not fit in memory); ``record=True``
keeps the trajectories too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from . import loop
from .codegen import inertial_parameters
from .controllers import CONTROLLERS, Controller, ControllerError
from .disturbances import Disturbance, NoDisturbance
from .exceptions import ReferenceSpecError
from .model import FRICTION_VELOCITY_SCALE, Robot
from .parameters import Payload, physical_parameters
from .references import Reference, Sinusoid
from .results import DEFAULT_BAND
from .simulation import DEFAULT_START, SimulationError, control_ratio, start_state, step_count

#: Metric names of :class:`BatchResult`, in the order of the study table.
METRICS = ("rms_error", "max_error", "error_after_settling", "rejection_time", "control_energy", "feedback_energy",
           "peak_torque", "saturated_fraction")


@dataclass
class BatchResult:
    """Per-point metrics of a batch (arrays of shape ``(N,)``).

    Attributes:
        metrics: As :meth:`lapgrasp.results.SimulationResult.metrics`, per point
            (``nan`` for a diverged point).
        diverged: Whether the point's state became non-finite.
        diverged_at: Time [s] it did (``nan`` if it did not).
        stable: The Routh-Hurwitz verdict of each point's gains, every joint.
        q, tau: Trajectories ``(T, n, N)`` when recorded.
    """

    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_at: np.ndarray
    stable: np.ndarray
    t: np.ndarray | None = None
    q: np.ndarray | None = None
    tau: np.ndarray | None = None
    info: dict = field(default_factory=dict)


def _per_point(name: str, value, n: int, N: int) -> np.ndarray:
    """``value`` as an ``(n, N)`` array: a scalar, ``(N,)`` (per point), ``(n, 1)`` (per joint) or ``(n, N)``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape in ((N,), (n, 1), (n, N), (1,)):
        out = np.broadcast_to(arr, (n, N)).astype(float, order="F")
        if not np.all(np.isfinite(out)):
            raise SimulationError(f"{name} has non-finite entries")
        return out
    raise SimulationError(f"{name} has shape {arr.shape}; give a scalar, ({N},) per point, ({n}, 1) per joint "
                          f"or ({n}, {N})")


def batch_size(*values) -> int:
    """N of a batch: the largest last dimension of the per-point arguments (1-D arrays are per point)."""
    return max([np.shape(v)[-1] for v in values if v is not None and np.ndim(v) >= 1] + [1])


def simulate_batch(
    robot: Robot,
    controller_type: str | type[Controller] | Controller,
    kp, kd, ki=0.0,
    reference: Reference | None = None,
    disturbance: Disturbance | None = None,
    duration: float = 10.0,
    dt: float = 1e-3,
    *,
    disturbance_scale=1.0,
    amplitude_scale=1.0,
    omega=None,
    mismatch=1.0,
    observer_gain=None,
    effort_limit=None,
    saturate: bool = False,
    anti_windup: str | None = None,
    tracking_time: float = 0.05,
    feedforward: bool = False,
    integrator: str = "rk4",
    control_dt: float | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    start: str = DEFAULT_START,
    band: float = DEFAULT_BAND,
    t_settle: float | None = None,
    threads: int | None = None,
    record: bool = False,
    backend: str = "compiled",
    gamma=None,
    bound_scale: float = 10.0,
    payload: Payload | None = None,
    payload_mass=None,
    rcm_gains=None,
) -> BatchResult:
    """Simulate N closed loops of ``robot`` at once.

    Args:
        robot: The plant (and, scaled by ``mismatch``, every controller's model).
        controller_type: A controller class or its scenario name (``computed-torque-integral``...); for a
            task-space law, a configured :class:`~lapgrasp.controllers.TaskSpaceComputedTorque`, whose path,
            trocar, orientation, posture gains and damping every point shares.
        kp, kd, ki, observer_gain: Gains, each a scalar, ``(N,)`` per point, ``(n, 1)``
            per joint or ``(n, N)``; N is the largest last dimension of the per-point arguments. For a
            task-space law, the tip's gains per world axis (``(3, 1)``, ``(3, N)``...; ``ki = 0``: PD), and
            ``rcm_gains`` its RCM's ``(kp, kd, ki)``, ``(3,)`` or ``(3, N)`` (default the template's).
        reference: Shared by all points; a :class:`~lapgrasp.references.Sinusoid` may be
            varied per point by ``amplitude_scale`` and ``omega`` [rad/s].
        disturbance: The base disturbance (a joint torque or a tool force),
            multiplied per point by ``disturbance_scale``.
        mismatch: Scale of the controller's inertial parameters against the plant's, per point.
        effort_limit: Effort limits [N m] (like the gains; default the robot's), with ``saturate``.
        anti_windup, tracking_time, feedforward: As the controllers' options.
        integrator, control_dt, q0, v0, start: As :func:`lapgrasp.simulation.simulate` (``q0``/``v0``
            shared; default by ``start``: at rest, or each point's own reference at t = 0).
        band: Band [rad] of the rejection time; t_settle: start [s] of "after settling"
            (default: the last quarter).
        threads: numba threads for the batch (default: numba's, one per core).
        record: Keep ``q`` and ``tau`` trajectories (memory: ``T x n x N``).
        backend: ``"compiled"`` or ``"reference"`` (:mod:`lapgrasp.loop`).
        gamma, bound_scale: The adaptive law's gain and projection box
            (:class:`~lapgrasp.controllers.AdaptiveComputedTorque`; ``kp`` is then its ``Lambda``,
            ``kd`` its ``K_D`` [N m s/rad], ``ki`` its ``K_I``), shared by every point.
        payload: A :class:`~lapgrasp.parameters.Payload` every plant grasps at its ``t0``;
            ``payload_mass`` [kg], per point, replaces its mass, its com and rotational inertia kept
            (0: no payload at that point).

    A task-space law's metrics add :data:`lapgrasp.loop.TASK_METRICS`, the tip and RCM errors [m] measured on
    each point's plant as the loop runs (its joint metrics are against the posture reference).

    Raises:
        SimulationError, ControllerError, LoopError: inconsistent arguments, before any step (LoopError:
            the loop's options, :class:`lapgrasp.loop.LoopOptions`, as on every path).
    """
    template = controller_type if isinstance(controller_type, Controller) else None
    if template is not None:
        cls = type(template)
    else:
        cls = CONTROLLERS[controller_type] if isinstance(controller_type, str) else controller_type
    if robot.nq != robot.nv:
        raise SimulationError("the batch simulator needs nq == nv")
    n = robot.nv
    disturbance = disturbance or NoDisturbance()
    tool = disturbance.frame
    ratio = control_ratio(control_dt, dt)
    options = loop.LoopOptions(integrator=integrator, ratio=ratio, saturate=saturate, anti_windup=anti_windup,
                               feedforward=feedforward, tool_force=tool is not None,
                               lossy=robot.lossy,
                               backend=backend).validate(cls.law_file)
    momentum = cls.momentum
    task = bool(loop.law_module(cls.law_file).USES_TASK)
    if task and template is None:
        raise ControllerError(f"{cls.__name__} tracks a task-space path: give simulate_batch a configured "
                              f"{cls.__name__} (its path and trocar), not its class or name")
    if template is not None and not task:
        raise ControllerError(f"give simulate_batch the class of {cls.__name__} (or its name), not an instance: "
                              "only a task-space law's instance carries what every point shares")
    if template is not None and template.robot.joint_names != robot.joint_names:
        raise SimulationError(f"the controller is for joints {template.robot.joint_names}; "
                              f"the plant has {robot.joint_names}")
    if rcm_gains is not None and not task:
        raise ControllerError(f"rcm_gains are a task-space law's; {cls.__name__} has no RCM")
    if rcm_gains is not None and np.ndim(rcm_gains) == 1:  # (kp, kd, ki) for every point, not one per point
        rcm_gains = np.asarray(rcm_gains, dtype=float)[:, None]
    adaptive = bool(loop.law_module(cls.law_file).USES_REGRESSOR)
    if adaptive != (gamma is not None):
        raise ControllerError(f"gamma is the adaptive law's; {cls.__name__} " + ("needs it" if adaptive else
                                                                              "takes none"))
    if payload_mass is not None and payload is None:
        raise SimulationError("payload_mass varies a payload: give payload=Payload(...) too")
    N = batch_size(kp, kd, ki, disturbance_scale, amplitude_scale, mismatch, omega, observer_gain, effort_limit,
                   payload_mass, rcm_gains)
    rows = 3 if task else n  # a task-space law's gains are the tip's, per world axis
    KP, KD, KI = (_per_point(name, g, rows, N) for name, g in (("kp", kp), ("kd", kd), ("ki", ki)))
    if np.any(KP <= 0) or np.any(KD <= 0):
        raise ControllerError("kp and kd must be > 0 at every point")
    if cls.integral and np.any(KI <= 0):
        raise ControllerError("ki must be > 0 at every point with integral action")
    if (adaptive or task) and np.any(KI < 0):
        raise ControllerError(f"ki must be >= 0 at every point of {cls.__name__}")
    if not cls.integral and not adaptive and not task and np.any(KI != 0):
        raise ControllerError(f"ki given to {cls.__name__}, which has no integral action")
    if momentum and observer_gain is None:
        raise ControllerError(f"{cls.__name__} needs observer_gain, K_O [1/s]")
    if not momentum and observer_gain is not None:
        raise ControllerError(f"observer_gain given to {cls.__name__}, which has no observer")
    KO = _per_point("observer_gain", observer_gain if momentum else 0.0, n, N)
    if momentum and np.any(KO <= 0):
        raise ControllerError("observer_gain must be > 0 1/s at every point")
    if momentum:
        robot._refuse_mimic("the momentum observer (it needs computeCoriolisMatrix)")
    stable = np.all((KD * KP > KI) if cls.integral or task else np.ones((n, N), bool), axis=0)  # adaptive: Lyapunov
    scale_d = _per_point("disturbance_scale", disturbance_scale, n, N)[0]
    s = _per_point("mismatch", mismatch, n, N)[0]
    if np.any(s <= 0):
        raise SimulationError("mismatch must be > 0 at every point")
    LIM = _per_point("effort_limit", robot.effort_limit[:, None] if effort_limit is None else effort_limit, n, N)
    if saturate and not np.all(np.isfinite(LIM) & (LIM > 0)):
        raise ControllerError("saturate=True needs positive, finite effort limits at every point")
    nz = n if (cls.integral or momentum) else 0
    basis, LP, theta_b = np.zeros(0, np.int64), np.zeros((N, 0)), np.zeros(0)
    if adaptive:  # the law of one controller, per point: its model is the robot's scaled by the mismatch
        template = cls(robot, 1.0, 1.0, gamma, bound_scale=bound_scale)
        basis, nz = template.basis, template.nz
        # as Robot.scaled: the inertial parameters scale, the joint losses do not (base() is linear)
        inertial = inertial_parameters(robot.model)
        losses = physical_parameters(robot.model, np.zeros_like(inertial))
        theta_b = s[:, None] * template.base.base(physical_parameters(robot.model) - losses)[None, :] \
            + template.base.base(losses)[None, :]
        r = bound_scale * (np.abs(theta_b) + np.abs(theta_b).max(axis=1, keepdims=True))
        LP = np.hstack([np.tile(template.gamma.ravel(), (N, 1)), theta_b - r, theta_b + r])
    if task:  # the template's parameters, its tip and RCM gains per point; the posture gains are the joint ones
        law = loop.law_module(cls.law_file)
        RCM = _per_point("rcm_gains", template.rcm_gains[:, None] if rcm_gains is None else rcm_gains, 3, N)
        if np.any(RCM[:2] <= 0) or np.any(RCM[2] < 0):
            raise ControllerError("rcm_gains must be (kp > 0, kd > 0, ki >= 0) at every point")
        if template.rcm is not None:
            stable &= RCM[1] * RCM[0] > RCM[2]
        LP = np.tile(template.law_parameters, (N, 1))
        LP[:, law.LP_KP:law.LP_KP + 3] = KP.T
        LP[:, law.LP_KD:law.LP_KD + 3] = KD.T
        LP[:, law.LP_KI:law.LP_KI + 3] = KI.T
        LP[:, law.LP_RCM_KP:law.LP_RCM_KI + 1] = RCM.T
        KP, KD = (np.tile(g[:, None], (1, N)) for g in (template.gains.kp, template.gains.kd))
        KI = np.zeros((n, N))
        nz = template.nz
    if not (np.isfinite(tracking_time) and tracking_time > 0):
        raise ControllerError(f"tracking_time must be > 0 s, got {tracking_time}")
    reference = reference if reference is not None else Sinusoid(0.0, n=n)
    try:
        reference = reference.for_joints(n)
    except ReferenceSpecError as e:
        raise SimulationError(str(e)) from e
    if feedforward and not disturbance.measurable:
        raise SimulationError("feedforward needs a measurable disturbance")
    tool_id = robot.frame_id(tool) if tool is not None else 0
    disturbance.check_size(n)
    steps = step_count(duration, dt, columns=3 * n)
    rk4 = integrator == "rk4"
    t = np.arange(steps + 1) * dt
    t_mid = t[:-1] + dt / 2

    # the reference: per point for a sinusoid (evaluated in the loop), else shared and precomputed
    sinusoid = isinstance(reference, Sinusoid)
    if sinusoid:
        A = (reference.amplitude[:, None] * _per_point("amplitude_scale", amplitude_scale, n, N)).T
        W = _per_point("omega", reference.omega[:, None] if omega is None else omega, n, N).T
        ref = ref_mid = np.zeros((1, 3 * n))
        qd0 = reference.offset + A * np.sin(reference.phase)
        vd0 = A * W * np.cos(reference.phase)
    else:
        if np.any(np.asarray(amplitude_scale) != 1.0) or omega is not None:
            raise SimulationError("amplitude_scale and omega vary a Sinusoid reference only")
        A = W = np.zeros((N, n))
        ref = np.hstack(reference(t))
        ref_mid = np.hstack(reference(t_mid)) if rk4 else np.zeros((1, 3 * n))
        qd0, vd0 = np.tile(ref[0, :n], (N, 1)), np.tile(ref[0, n:2 * n], (N, 1))
    inputs = disturbance.forces if tool is not None else (lambda times: disturbance.torques(times, n))
    dist = np.asarray(inputs(t), float)
    dist_mid = np.asarray(inputs(t_mid), float) if rk4 else np.zeros((1, dist.shape[1]))
    meas = np.zeros((1, n))
    if feedforward:
        if disturbance.sensor is not None:
            disturbance.sensor.reset()
        meas = np.array([disturbance.measure(float(tk), n) for tk in t])

    q_init, v_init = start_state(start, qd0, vd0, None if q0 is None else np.tile(np.asarray(q0, float), (N, 1)),
                                   None if v0 is None else np.tile(np.asarray(v0, float), (N, 1)))
    theta = inertial_parameters(robot.model)
    c_theta = s[:, None] * theta[None, :]
    p_payload, k_payload = None, None
    if payload is not None:
        masses = np.full(N, payload.mass) if payload_mass is None else \
            _per_point("payload_mass", payload_mass, n, N)[0]
        if np.any(masses < 0):
            raise SimulationError("payload_mass must be >= 0 kg at every point")
        # the payload of each mass, its com and rotational inertia kept (0 kg: none)
        held = {m: (replace(payload, mass=float(m)).parameters_in(robot.model) if m > 0 else np.zeros_like(theta))
                for m in np.unique(masses)}
        p_payload = theta[None, :] + np.array([held[m] for m in masses])
        k_payload = int(round(payload.t0 / dt))
        if k_payload > steps:
            raise SimulationError(f"the payload is grasped at t0 = {payload.t0:g} s, after the run ends")
    # the momentum observer starts at w = M(q0) v0 (the controller's model), so its estimate starts at zero
    z0 = np.zeros((N, nz))
    if adaptive:
        z0[:, :basis.size] = theta_b
    if momentum:
        data = robot.model.createData()
        for j in range(N):
            z0[j] = s[j] * (loop.symmetric_from_upper(pin.crba(robot.model, data, q_init[j])) @ v_init[j])
    KB = np.zeros((n, N))
    if anti_windup == "back-calculation":
        law = loop.law_module(cls.law_file)
        torque_per_state = law.torque_per_state(KI, np.diag(robot.mass_matrix(robot.neutral()))[:, None]) * s[None, :]
        KB = 1.0 / (tracking_time * torque_per_state)
    tref = tref_mid = None
    if task:  # the task path, sampled as simulate samples it
        tref = template.task_reference(t)
        tref_mid = template.task_reference(t_mid) if rk4 else np.zeros((1, 9))
    k_settle = int(np.ceil(((0.75 * duration) if t_settle is None else t_settle) / dt - 1e-9))
    shared = loop.Shared(
        p_theta=theta, nz=nz, basis=basis, k_payload=k_payload,
        steps=steps, dt=dt, ref=ref, ref_mid=ref_mid, dist=dist, dist_mid=dist_mid, meas=meas,
        damping=np.asarray(robot.model.damping), friction=np.asarray(robot.model.friction),
        inv_eps=1.0 / FRICTION_VELOCITY_SCALE, band=band, k_settle=k_settle, sinusoid=sinusoid,
        phase=reference.phase if sinusoid else None, offset=reference.offset if sinusoid else None,
        tref=tref, tref_mid=tref_mid)
    points = loop.Points(x0=np.hstack([q_init, v_init, z0]), kp=KP.T, kd=KD.T, ki=KI.T, ko=KO.T, kb=KB.T,
                         lim=LIM.T if saturate else np.full((N, n), np.inf),
                         dscale=scale_d, c_theta=c_theta, amp=A, omega=W, lp=LP, p_payload=p_payload)
    bound = loop.bind(robot.model, robot.model, tool_id, backend, template.task_frames if task else ())
    if threads is not None:
        import numba

        saved = numba.get_num_threads()
        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    try:
        rec, met, counts = loop.run(bound, cls.law_file, options, shared, points, record=record)
    finally:
        if threads is not None:
            numba.set_num_threads(saved)
    metrics = loop.finish_metrics(met, counts, n, dt, steps, task=task)
    diverged = np.isnan(metrics["rms_error"])
    first_bad = np.where(met[:, loop.core.MET_DIVERGED] >= 0, met[:, loop.core.MET_DIVERGED], counts)
    diverged_at = np.where(diverged, first_bad * dt, math.nan)
    Q = U = None
    if record:
        Q = np.transpose(rec[:, :, :n], (1, 2, 0))
        U = np.transpose(rec[:, :, 3 * n:4 * n], (1, 2, 0))
    return BatchResult(metrics=metrics, diverged=diverged, diverged_at=diverged_at, stable=stable,
                       t=t if record else None, q=Q, tau=U, info={"N": N, "steps": steps, "dt": dt})
