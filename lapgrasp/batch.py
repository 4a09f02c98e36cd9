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

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np
import pinocchio as pin

from . import loop
from .codegen import inertial_parameters
from .controllers import CONTROLLERS, AdaptiveComputedTorque, Controller, TaskSpaceComputedTorque
from .disturbances import Disturbance, NoDisturbance
from .exceptions import ControllerError, ReferenceSpecError, SimulationError
from .model import FRICTION_VELOCITY_SCALE, Robot
from .parameters import Payload, physical_parameters
from .references import Reference, Sinusoid
from .results import DEFAULT_BAND, DEFAULT_HOLD
from .simulation import DEFAULT_START, control_ratio, disturbance_samples, rejection_event, start_state, step_count

if TYPE_CHECKING:  # pragma: no cover
    import types

    from ._typing import ArrayLike, BoolArray, FloatArray, IntArray
    from .controllers import GainLike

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
        t: Sample times [s], ``(T,)``, when recorded.
        q, tau: Trajectories ``(T, n, N)`` when recorded.
        info: The batch's size ``N``, its ``steps`` and ``dt`` [s].
    """

    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    diverged_at: np.ndarray
    stable: np.ndarray
    t: np.ndarray | None = None
    q: np.ndarray | None = None
    tau: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)


def _per_point(name: str, value: ArrayLike, n: int, N: int) -> FloatArray:
    """``value`` as an ``(n, N)`` array: a scalar, ``(N,)`` (per point), ``(n, 1)`` (per joint) or ``(n, N)``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape in ((N,), (n, 1), (n, N), (1,)):
        out = np.broadcast_to(arr, (n, N)).astype(float, order="F")
        if not np.all(np.isfinite(out)):
            raise SimulationError(f"{name} has non-finite entries")
        return out
    raise SimulationError(f"{name} has shape {arr.shape}; give a scalar, ({N},) per point, ({n}, 1) per joint "
                          f"or ({n}, {N})")


def batch_size(*values: ArrayLike | None) -> int:
    """N of a batch: the largest last dimension of the per-point arguments (1-D arrays are per point).

    Args:
        values: The per-point arguments; ``None`` and scalars do not count.
    """
    sizes: list[int] = [np.shape(v)[-1] for v in values if v is not None and np.ndim(v) >= 1]
    return max(sizes + [1])


def simulate_batch(
    robot: Robot,
    controller_type: str | type[Controller] | Controller,
    kp: ArrayLike, kd: ArrayLike, ki: ArrayLike = 0.0,
    reference: Reference | None = None,
    disturbance: Disturbance | None = None,
    duration: float = 10.0,
    dt: float = 1e-3,
    *,
    disturbance_scale: ArrayLike = 1.0,
    amplitude_scale: ArrayLike = 1.0,
    omega: ArrayLike | None = None,
    mismatch: ArrayLike = 1.0,
    observer_gain: ArrayLike | None = None,
    effort_limit: ArrayLike | None = None,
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
    gamma: GainLike | None = None,
    bound_scale: float = 10.0,
    payload: Payload | None = None,
    payload_mass: ArrayLike | None = None,
    rcm_gains: ArrayLike | None = None,
) -> BatchResult:
    """Simulate N closed loops of ``robot`` at once.

    Gains, and every other per-point argument, are each a scalar, ``(N,)`` per point, ``(n, 1)`` per joint
    or ``(n, N)``; N is the largest last dimension of the per-point arguments.

    Args:
        robot: The plant (and, scaled by ``mismatch``, every controller's model).
        controller_type: A controller class or its scenario name (``computed-torque-integral``...); for a
            task-space law, a configured :class:`~lapgrasp.controllers.TaskSpaceComputedTorque`, whose path,
            trocar, orientation, posture gains and damping every point shares.
        kp: The gain k_p [1/s^2]. For a task-space law, the tip's gains per world axis (``(3, 1)``,
            ``(3, N)``...); for the adaptive law, its ``Lambda`` [1/s].
        kd: The gain k_d [1/s], as ``kp`` (the adaptive law: its ``K_D`` [N m s/rad]).
        ki: The gain k_i [1/s^3], as ``kp`` (a task-space law: ``ki = 0`` is PD; the adaptive law: its ``K_I``).
        reference: Shared by all points; a :class:`~lapgrasp.references.Sinusoid` may be
            varied per point by ``amplitude_scale`` and ``omega`` [rad/s].
        disturbance: The base disturbance (a joint torque or a tool force),
            multiplied per point by ``disturbance_scale``.
        duration: Simulated time [s], a whole number of steps.
        dt: Plant step [s].
        disturbance_scale: The base disturbance's scale, per point.
        amplitude_scale: The sinusoid reference's amplitude scale, per point.
        omega: The sinusoid reference's frequency [rad/s] (default the reference's).
        mismatch: Scale of the controller's inertial parameters against the plant's, per point.
        observer_gain: The observer gain K_O [1/s] of an observer law, as the gains.
        effort_limit: Effort limits [N m] (like the gains; default the robot's), with ``saturate``.
        saturate: Clip the commands at the effort limits, as the controllers' option.
        anti_windup: As the controllers' option.
        tracking_time: As the controllers' option [s].
        feedforward: As the controllers' option.
        integrator: As :func:`lapgrasp.simulation.simulate`.
        control_dt: As :func:`lapgrasp.simulation.simulate` [s].
        q0: Initial position [rad], shared; default by ``start``.
        v0: Initial velocity [rad/s], shared; default by ``start``.
        start: As :func:`lapgrasp.simulation.simulate`: at rest, or each point's own reference at t = 0.
        band: Band [rad] of the rejection time.
        t_settle: Start [s] of "after settling" (default: the last quarter).
        threads: numba threads for the batch (default: numba's, one per core).
        record: Keep ``q`` and ``tau`` trajectories (memory: ``T x n x N``).
        backend: ``"compiled"`` or ``"reference"`` (:mod:`lapgrasp.loop`).
        gamma: The adaptive law's gain (:class:`~lapgrasp.controllers.AdaptiveComputedTorque`), shared by
            every point.
        bound_scale: The adaptive law's projection box, shared by every point.
        payload: A :class:`~lapgrasp.parameters.Payload` every plant grasps at its ``t0``.
        payload_mass: The payload's mass [kg], per point: it replaces the payload's mass, its com and
            rotational inertia kept (0: no payload at that point).
        rcm_gains: A task-space law's RCM gains ``(kp, kd, ki)``, ``(3,)`` or ``(3, N)`` (default the
            template's).

    A task-space law's metrics add :data:`lapgrasp.loop.TASK_METRICS`, the tip and RCM errors [m] measured on
    each point's plant as the loop runs (its joint metrics are against the posture reference).

    Raises:
        SimulationError, ControllerError, LoopError: inconsistent arguments, before any step (LoopError:
            the loop's options, :class:`lapgrasp.loop.LoopOptions`, as on every path).
    """
    template, cls = _controller_class(controller_type)
    if robot.nq != robot.nv:
        raise SimulationError("the batch simulator needs nq == nv")
    n = robot.nv
    disturbance = disturbance or NoDisturbance()
    tool = disturbance.frame
    ratio = control_ratio(control_dt, dt, duration)
    options = loop.LoopOptions(integrator=integrator, ratio=ratio, saturate=saturate, anti_windup=anti_windup,
                               feedforward=feedforward, tool_force=tool is not None,
                               lossy=robot.lossy,
                               backend=backend).validate(cls.law_file)
    momentum = cls.momentum
    law = loop.law_module(cls.law_file)
    task, adaptive = bool(law.USES_TASK), bool(law.USES_REGRESSOR)
    _check_law(robot, cls, template, task=task, adaptive=adaptive, rcm_gains=rcm_gains, gamma=gamma)
    if rcm_gains is not None and np.ndim(rcm_gains) == 1:  # (kp, kd, ki) for every point, not one per point
        rcm_gains = np.asarray(rcm_gains, dtype=float)[:, None]
    if payload_mass is not None and payload is None:
        raise SimulationError("payload_mass varies a payload: give payload=Payload(...) too")
    N = batch_size(kp, kd, ki, disturbance_scale, amplitude_scale, mismatch, omega, observer_gain, effort_limit,
                   payload_mass, rcm_gains)
    rows = 3 if task else n  # a task-space law's gains are the tip's, per world axis
    KP, KD, KI, KO = _gains(cls, kp, kd, ki, observer_gain, rows, n, N, task=task, adaptive=adaptive)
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
    task_law = cast(TaskSpaceComputedTorque, template) if task else None  # checked: a task-space law's instance
    if gamma is not None:  # the adaptive law (_check_law): the law of one controller, per point
        # its model is the robot's scaled by the mismatch
        adaptive_law = cast(type[AdaptiveComputedTorque], cls)(robot, 1.0, 1.0, gamma, bound_scale=bound_scale)
        basis, nz = adaptive_law.basis, adaptive_law.nz
        theta_b, LP = _adaptive_points(robot, adaptive_law, s, bound_scale, N)
    if task_law is not None:  # the template's parameters, its tip and RCM gains per point; posture: the joints'
        LP, KP, KD, KI, rcm_stable = _task_points(law, task_law, KP, KD, KI, rcm_gains, n, N)
        stable &= rcm_stable
        nz = task_law.nz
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
    t = np.arange(steps + 1, dtype=float) * dt
    t_mid = t[:-1] + dt / 2 if integrator == "rk4" else None
    ref = _reference_points(reference, n, N, t, t_mid, amplitude_scale=amplitude_scale, omega=omega)
    dist, dist_mid, meas = disturbance_samples(disturbance, n, t, t_mid, feedforward=feedforward)

    q_init, v_init = start_state(start, ref.q0, ref.v0, None if q0 is None else np.tile(np.asarray(q0, float), (N, 1)),
                                   None if v0 is None else np.tile(np.asarray(v0, float), (N, 1)))
    theta = inertial_parameters(robot.model)
    c_theta = s[:, None] * theta[None, :]
    p_payload, k_payload = _payload_points(payload, payload_mass, robot, theta, n, N, dt, steps)
    z0 = _initial_state(robot, nz, s, q_init, v_init, theta_b if adaptive else None, momentum=momentum)
    KB = np.zeros((n, N))
    if anti_windup == "back-calculation":
        torque_per_state = law.torque_per_state(KI, np.diag(robot.mass_matrix(robot.neutral()))[:, None]) * s[None, :]
        KB = 1.0 / (tracking_time * torque_per_state)
    tref = tref_mid = None
    if task_law is not None:  # the task path, sampled as simulate samples it
        tref = task_law.task_reference(t)
        tref_mid = task_law.task_reference(t_mid) if t_mid is not None else np.zeros((1, 9))
    k_settle = int(np.ceil(((0.75 * duration) if t_settle is None else t_settle) / dt - 1e-9))
    shared = loop.Shared(
        p_theta=theta, nz=nz, basis=basis, k_payload=k_payload,
        steps=steps, dt=dt, ref=ref.ref, ref_mid=ref.ref_mid, dist=dist, dist_mid=dist_mid, meas=meas,
        damping=np.asarray(robot.model.damping), friction=np.asarray(robot.model.friction),
        inv_eps=1.0 / FRICTION_VELOCITY_SCALE, band=band, k_settle=k_settle, sinusoid=ref.phase is not None,
        phase=ref.phase, offset=ref.offset, tref=tref, tref_mid=tref_mid)
    points = loop.Points(x0=np.hstack([q_init, v_init, z0]), kp=KP.T, kd=KD.T, ki=KI.T, ko=KO.T, kb=KB.T,
                         lim=LIM.T if saturate else np.full((N, n), np.inf),
                         dscale=scale_d, c_theta=c_theta, amp=ref.amp, omega=ref.omega, lp=LP, p_payload=p_payload)
    bound = loop.bind(robot.model, robot.model, tool_id, backend, task_law.task_frames if task_law is not None else ())
    with _numba_threads(threads):
        rec, met, counts = loop.run(bound, cls.law_file, options, shared, points, record=record)
    metrics = loop.finish_metrics(met, counts, n, dt, steps, hold=DEFAULT_HOLD, task=task,
                                  k_event=_event_samples(disturbance, k_payload, p_payload, theta, t, N))
    diverged = np.isnan(metrics["rms_error"])
    first_bad = np.where(met[:, loop.core.MET_DIVERGED] >= 0, met[:, loop.core.MET_DIVERGED], counts)
    diverged_at = np.where(diverged, first_bad * dt, math.nan)
    Q = U = None
    if rec is not None:  # record=True
        Q = np.transpose(rec[:, :, :n], (1, 2, 0))
        U = np.transpose(rec[:, :, 3 * n:4 * n], (1, 2, 0))
    return BatchResult(metrics=metrics, diverged=diverged, diverged_at=diverged_at, stable=stable,
                       t=t if record else None, q=Q, tau=U, info={"N": N, "steps": steps, "dt": dt})


def _controller_class(controller_type: str | type[Controller] | Controller) -> tuple[Controller | None,
                                                                                      type[Controller]]:
    """``(template, class)``: a controller given as an instance (a task-space law's), a class or a name."""
    if isinstance(controller_type, Controller):
        return controller_type, type(controller_type)
    if isinstance(controller_type, str):
        return None, CONTROLLERS[controller_type]
    return None, controller_type


def _check_law(robot: Robot, cls: type[Controller], template: Controller | None, *, task: bool, adaptive: bool,
               rcm_gains: ArrayLike | None, gamma: ArrayLike | None) -> None:
    """Refuse a controller given in a form its law cannot take, or options of another law."""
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
    if adaptive != (gamma is not None):
        raise ControllerError(f"gamma is the adaptive law's; {cls.__name__} " + ("needs it" if adaptive else
                                                                              "takes none"))


def _gains(cls: type[Controller], kp: ArrayLike, kd: ArrayLike, ki: ArrayLike, observer_gain: ArrayLike | None,
           rows: int, n: int, N: int, *, task: bool,
           adaptive: bool) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(KP, KD, KI, KO)`` per point, ``(rows, N)`` and ``(n, N)`` for ``KO``, checked against the law."""
    KP, KD, KI = (_per_point(name, g, rows, N) for name, g in (("kp", kp), ("kd", kd), ("ki", ki)))
    if np.any(KP <= 0) or np.any(KD <= 0):
        raise ControllerError("kp and kd must be > 0 at every point")
    if cls.integral and np.any(KI <= 0):
        raise ControllerError("ki must be > 0 at every point with integral action")
    if (adaptive or task) and np.any(KI < 0):
        raise ControllerError(f"ki must be >= 0 at every point of {cls.__name__}")
    if not cls.integral and not adaptive and not task and np.any(KI != 0):
        raise ControllerError(f"ki given to {cls.__name__}, which has no integral action")
    momentum = cls.momentum
    if momentum and observer_gain is None:
        raise ControllerError(f"{cls.__name__} needs observer_gain, K_O [1/s]")
    if not momentum and observer_gain is not None:
        raise ControllerError(f"observer_gain given to {cls.__name__}, which has no observer")
    KO = _per_point("observer_gain", observer_gain if observer_gain is not None else 0.0, n, N)
    if momentum and np.any(KO <= 0):
        raise ControllerError("observer_gain must be > 0 1/s at every point")
    return KP, KD, KI, KO


def _adaptive_points(robot: Robot, law: AdaptiveComputedTorque, s: FloatArray, bound_scale: float,
                     N: int) -> tuple[FloatArray, FloatArray]:
    """The adaptive law's initial estimate ``theta_b`` ``(N, nb)`` and its parameters (Gamma, box) per point."""
    # as Robot.scaled: the inertial parameters scale, the joint losses do not (base() is linear)
    inertial = inertial_parameters(robot.model)
    losses = physical_parameters(robot.model, np.zeros_like(inertial))
    theta_b = s[:, None] * law.base.base(physical_parameters(robot.model) - losses)[None, :] \
        + law.base.base(losses)[None, :]
    r = bound_scale * (np.abs(theta_b) + np.abs(theta_b).max(axis=1, keepdims=True))
    return theta_b, np.hstack([np.tile(law.gamma.ravel(), (N, 1)), theta_b - r, theta_b + r])


def _task_points(law: types.ModuleType, template: TaskSpaceComputedTorque, KP: FloatArray, KD: FloatArray,
                 KI: FloatArray, rcm_gains: ArrayLike | None, n: int,
                 N: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    """A task-space law's points: ``(LP, KP, KD, KI, rcm_stable)``.

    The tip's gains (``KP``, ``KD``, ``KI``, ``(3, N)``) and the RCM's go into the law's parameters ``LP``;
    the joint gains returned are the template's posture gains; ``rcm_stable`` is the RCM's Routh-Hurwitz verdict.
    """
    RCM = _per_point("rcm_gains", template.rcm_gains[:, None] if rcm_gains is None else rcm_gains, 3, N)
    if np.any(RCM[:2] <= 0) or np.any(RCM[2] < 0):
        raise ControllerError("rcm_gains must be (kp > 0, kd > 0, ki >= 0) at every point")
    rcm_stable = RCM[1] * RCM[0] > RCM[2] if template.rcm is not None else np.ones(N, bool)
    LP = np.tile(template.law_parameters, (N, 1))
    LP[:, law.LP_KP:law.LP_KP + 3] = KP.T
    LP[:, law.LP_KD:law.LP_KD + 3] = KD.T
    LP[:, law.LP_KI:law.LP_KI + 3] = KI.T
    LP[:, law.LP_RCM_KP:law.LP_RCM_KI + 1] = RCM.T
    posture_kp, posture_kd = (np.tile(g[:, None], (1, N)) for g in (template.gains.kp, template.gains.kd))
    return LP, posture_kp, posture_kd, np.zeros((n, N)), rcm_stable


class _ReferencePoints(NamedTuple):
    """A batch's reference as the loop takes it."""

    ref: FloatArray  #: samples ``(q_d, v_d, a_d)`` at ``t``, shared (a sinusoid: one row of zeros)
    ref_mid: FloatArray  #: the same at the steps' midpoints (one row of zeros without)
    amp: FloatArray  #: a sinusoid's amplitude [rad] per point, ``(N, n)`` (zeros for another reference)
    omega: FloatArray  #: a sinusoid's frequency [rad/s] per point, ``(N, n)``
    q0: FloatArray  #: the reference's position at t = 0 per point [rad], ``(N, n)``
    v0: FloatArray  #: its velocity at t = 0 per point [rad/s], ``(N, n)``
    phase: FloatArray | None  #: a sinusoid's phase [rad] (``None``: not a sinusoid)
    offset: FloatArray | None  #: a sinusoid's offset [rad]


def _reference_points(reference: Reference, n: int, N: int, t: FloatArray, t_mid: FloatArray | None, *,
                      amplitude_scale: ArrayLike, omega: ArrayLike | None) -> _ReferencePoints:
    """The reference: per point for a sinusoid (evaluated in the loop), else shared and precomputed."""
    if isinstance(reference, Sinusoid):
        phase, offset = np.asarray(reference.phase), np.asarray(reference.offset)
        A = (np.asarray(reference.amplitude)[:, None] * _per_point("amplitude_scale", amplitude_scale, n, N)).T
        W = _per_point("omega", np.asarray(reference.omega)[:, None] if omega is None else omega, n, N).T
        none = np.zeros((1, 3 * n))
        return _ReferencePoints(none, none, A, W, offset + A * np.sin(phase), A * W * np.cos(phase), phase, offset)
    if np.any(np.asarray(amplitude_scale) != 1.0) or omega is not None:
        raise SimulationError("amplitude_scale and omega vary a Sinusoid reference only")
    zeros = np.zeros((N, n))
    ref = np.hstack(reference(t))
    ref_mid = np.hstack(reference(t_mid)) if t_mid is not None else np.zeros((1, 3 * n))
    return _ReferencePoints(ref, ref_mid, zeros, zeros, np.tile(ref[0, :n], (N, 1)),
                            np.tile(ref[0, n:2 * n], (N, 1)), None, None)


def _payload_points(payload: Payload | None, payload_mass: ArrayLike | None, robot: Robot, theta: FloatArray,
                    n: int, N: int, dt: float, steps: int) -> tuple[FloatArray | None, int | None]:
    """The plant's parameters per point once it holds its payload, and the sample it grasps it at."""
    if payload is None:
        return None, None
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
    return p_payload, k_payload


def _event_samples(disturbance: Disturbance, k_payload: int | None, p_payload: FloatArray | None,
                   theta: FloatArray, t: FloatArray, N: int) -> IntArray:
    """The sample each point's rejection time counts from (:func:`lapgrasp.simulation.rejection_event`).

    Args:
        disturbance: The base disturbance (a step's onset is every point's event).
        k_payload: The sample the plants grasp their payload at (``None``: no payload).
        p_payload: The plant's parameters per point once it holds its payload, ``(N, parameters)``.
        theta: The plant's parameters without it.
        t: The sample times [s].
        N: The number of points.
    """
    k_event = np.full(N, rejection_event(disturbance, None, t)[0], dtype=np.int64)
    if k_payload is not None and p_payload is not None:
        held = np.any(p_payload != theta[None, :], axis=1)  # payload_mass 0: that point grasps nothing
        k_event[held] = rejection_event(disturbance, k_payload, t)[0]
    return k_event


def _initial_state(robot: Robot, nz: int, s: FloatArray, q_init: FloatArray, v_init: FloatArray,
                   theta_b: FloatArray | None, *, momentum: bool) -> FloatArray:
    """Each point's initial law state ``(N, nz)``: the adaptive law's estimate, the observer's momentum."""
    N = len(s)
    z0 = np.zeros((N, nz))
    if theta_b is not None:
        z0[:, :theta_b.shape[1]] = theta_b
    if momentum:  # the momentum observer starts at w = M(q0) v0 (the controller's model): its estimate at zero
        data = robot.model.createData()
        for j in range(N):
            z0[j] = s[j] * (loop.symmetric_from_upper(pin.crba(robot.model, data, q_init[j])) @ v_init[j])
    return z0


@contextlib.contextmanager
def _numba_threads(threads: int | None) -> Iterator[None]:
    """Run the block on ``threads`` numba threads (at most numba's pool; ``None``: as set), then restore."""
    if threads is None:
        yield
        return
    import numba

    saved = numba.get_num_threads()
    # numba.config sets its settings through globals() at import, which mypy cannot see
    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        numba.set_num_threads(saved)
