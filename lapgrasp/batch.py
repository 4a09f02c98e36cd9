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
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from . import loop
from .controllers.base import Controller
from .disturbances import Disturbance, NoDisturbance
from .exceptions import ControllerError, ReferenceSpecError, SimulationError
from .model import FRICTION_VELOCITY_SCALE, Robot
from .parameters import Payload
from .plant import plant_slots, plant_state_names
from .references import Reference, Sinusoid
from .results import DEFAULT_BAND, DEFAULT_HOLD
from .simulation import (
    DEFAULT_START,
    control_ratio,
    disturbance_samples,
    law_points,
    plant_of,
    plant_theta,
    rejection_event,
    start_state,
    step_count,
    task_samples,
)

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Mapping, Sequence

    from ._typing import ArrayLike, BoolArray, FloatArray, IntArray
    from .plant import Component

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
    controller: Controller,
    overrides: Mapping[str, ArrayLike] | None = None,
    reference: Reference | None = None,
    disturbance: Disturbance | None = None,
    duration: float = 10.0,
    dt: float = 1e-3,
    *,
    disturbance_scale: ArrayLike = 1.0,
    amplitude_scale: ArrayLike = 1.0,
    omega: ArrayLike | None = None,
    effort_limit: ArrayLike | None = None,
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
    payload: Payload | None = None,
    payload_mass: ArrayLike | None = None,
    components: Sequence[Component] = (),
) -> BatchResult:
    """Simulate N closed loops of ``robot`` at once: ``controller``'s law, some of its keys changed per point.

    Each point runs ``controller.at_point(...)``: the template's law, made by the constructor it was made
    by, with the point's values of ``overrides`` (:meth:`~lapgrasp.controllers.Controller.point_keys`:
    ``kp``, ``kd``, ``ki``, ``observer_gain``, ``T_f``, ``model_scale``, ``rcm_gains``, ... whatever the law
    declares), so each point is validated as a single run is and equals its own :func:`lapgrasp.simulate`.
    The options (saturation, anti-windup, feed-forward) are the template's. Every per-point value is a
    scalar, ``(N,)`` per point, ``(r, 1)`` per entry (joint, axis) or ``(r, N)``; N is the largest last
    dimension of the per-point values.

    Args:
        robot: The plant.
        controller: The template: a configured controller of any law (its model, path, trocar, options).
        overrides: Per-point values of the law's keys; ``model_scale`` runs the point's law on the plant's
            model scaled by it (model error), else on the template's own model. A plant component's keys
            (:attr:`~lapgrasp.plant.Component.POINT_KEYS`) are named ``<file>.<key>``: ``tissue.stiffness``,
            ``rigid.damping``.
        reference: Shared by all points; a :class:`~lapgrasp.references.Sinusoid` may be
            varied per point by ``amplitude_scale`` and ``omega`` [rad/s].
        disturbance: The base disturbance (a joint torque or a tool force),
            multiplied per point by ``disturbance_scale``.
        duration: Simulated time [s], a whole number of steps.
        dt: Plant step [s].
        disturbance_scale: The base disturbance's scale, per point.
        amplitude_scale: The sinusoid reference's amplitude scale, per point.
        omega: The sinusoid reference's frequency [rad/s] (default the reference's).
        effort_limit: Effort limits [N m] per point (default the template's), for a template that saturates.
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
        payload: A :class:`~lapgrasp.parameters.Payload` every plant grasps at its ``t0``.
        payload_mass: The payload's mass [kg], per point: it replaces the payload's mass, its com and
            rotational inertia kept (0: no payload at that point).
        components: The plant's components beside its rigid body, as :func:`lapgrasp.simulation.simulate`
            takes them, shared by the points.

    A task-space law's metrics add :data:`lapgrasp.loop.TASK_METRICS`, the tip and RCM errors [m] measured on
    each point's plant as the loop runs (its joint metrics are against the posture reference).

    Raises:
        SimulationError, ControllerError, LoopError: inconsistent arguments, before any step (LoopError:
            the loop's options, :class:`lapgrasp.loop.LoopOptions`, as on every path).
    """
    if not isinstance(controller, Controller):
        raise ControllerError(f"simulate_batch takes a configured controller as its template, got "
                              f"{type(controller).__name__}; make one (a scenario's build() gives one)")
    if controller.robot.joint_names != robot.joint_names:
        raise SimulationError(f"the controller is for joints {controller.robot.joint_names}; "
                              f"the plant has {robot.joint_names}")
    if robot.nq != robot.nv:
        raise SimulationError("the batch simulator needs nq == nv")
    n = robot.nv
    overrides = dict(overrides or {})
    plant = plant_of(robot, components)
    keys = controller.point_keys()
    plant_keys = {f"{c.FILE}.{key}": (i, key) for i, c in enumerate(plant) for key in c.POINT_KEYS}
    for key in overrides:
        if key not in keys and key not in plant_keys:
            raise ControllerError(f"{key!r} is not a key {type(controller).__name__} or the plant varies per point; "
                                  f"they vary: {', '.join([*keys, *plant_keys])}")
    disturbance = disturbance or NoDisturbance()
    tool = disturbance.frame
    ratio = control_ratio(control_dt, dt, duration)
    saturate = controller.limit is not None
    options = loop.LoopOptions(integrator=integrator, ratio=ratio, saturate=saturate,
                               anti_windup=controller.anti_windup, feedforward=controller.feedforward,
                               tool_force=tool is not None, backend=backend).validate(controller.law_file)
    if payload_mass is not None and payload is None:
        raise SimulationError("payload_mass varies a payload: give payload=Payload(...) too")
    N = batch_size(*overrides.values(), disturbance_scale, amplitude_scale, omega, effort_limit, payload_mass)
    per_point = {key: _per_point(key, value, max(len(controller.entries(key)), 1), N)
                 for key, value in overrides.items() if key not in plant_keys}
    plant_values = {where: _per_point(key, value, np.size(_plant_value(plant, where)), N)
                    for key, value in overrides.items() if (where := plant_keys.get(key)) is not None}
    plants = _point_plants(plant, plant_values, N)
    scale_d = _per_point("disturbance_scale", disturbance_scale, n, N)[0]
    if effort_limit is not None and not saturate:
        raise SimulationError("effort_limit is the limit a saturating controller clips at; the template does not "
                              "saturate")
    limit = controller.limit
    LIM = np.full((n, N), np.inf) if limit is None else \
        _per_point("effort_limit", limit[:, None] if effort_limit is None else effort_limit, n, N)
    if saturate and not np.all(np.isfinite(LIM) & (LIM > 0)):
        raise ControllerError("saturate=True needs positive, finite effort limits at every point")
    reference = reference if reference is not None else Sinusoid(0.0, n=n)
    try:
        reference = reference.for_joints(n)
    except ReferenceSpecError as e:
        raise SimulationError(str(e)) from e
    if controller.feedforward and not disturbance.measurable:
        raise SimulationError("feedforward needs a measurable disturbance")
    tool_id = robot.frame_id(tool) if tool is not None else 0
    disturbance.check_size(n)
    steps = step_count(duration, dt, columns=3 * n)
    t = np.arange(steps + 1, dtype=float) * dt
    t_mid = t[:-1] + dt / 2 if integrator == "rk4" else None
    ref = _reference_points(reference, n, N, t, t_mid, amplitude_scale=amplitude_scale, omega=omega)
    dist, dist_mid, meas = disturbance_samples(disturbance, n, t, t_mid, feedforward=controller.feedforward)

    q_init, v_init = start_state(start, ref.q0, ref.v0, None if q0 is None else np.tile(np.asarray(q0, float), (N, 1)),
                                   None if v0 is None else np.tile(np.asarray(v0, float), (N, 1)))
    laws = _point_controllers(robot, controller, per_point, N)
    theta = plant_theta(plant, robot)
    p_payload, k_payload = _payload_points(payload, payload_mass, robot, theta, n, N, dt, steps)
    tref, tref_mid = task_samples(controller, t, t_mid)
    k_settle = int(np.ceil(((0.75 * duration) if t_settle is None else t_settle) / dt - 1e-9))
    shared = loop.Shared(
        p_theta=theta, plant=plant_slots(plant), nz=controller.nz, basis=controller.basis, k_payload=k_payload,
        steps=steps, dt=dt, ref=ref.ref, ref_mid=ref.ref_mid, dist=dist, dist_mid=dist_mid, meas=meas,
        inv_eps=1.0 / FRICTION_VELOCITY_SCALE, band=band, k_settle=k_settle, sinusoid=ref.phase is not None,
        phase=ref.phase, offset=ref.offset, tref=tref, tref_mid=tref_mid)
    points = loop.Points(**law_points(laws, q_init, v_init, plants), lim=LIM.T, dscale=scale_d, amp=ref.amp,
                         omega=ref.omega, p_payload=p_payload)
    bound = loop.bind(controller.model, robot.model, tool_id, backend, controller.task_frames)
    with _numba_threads(threads):
        rec, met, counts = loop.run(bound, controller.law_file, options, shared, points, record=record)
    metrics = loop.finish_metrics(met, counts, n, dt, steps, hold=DEFAULT_HOLD, task=tref is not None,
                                  k_event=_event_samples(disturbance, k_payload, p_payload, theta, t, N))
    diverged = np.isnan(metrics["rms_error"])
    first_bad = np.where(met[:, loop.core.MET_DIVERGED] >= 0, met[:, loop.core.MET_DIVERGED], counts)
    diverged_at = np.where(diverged, first_bad * dt, math.nan)
    Q = U = None
    if rec is not None:  # record=True
        lay = loop.record_layout(n, controller.nz, task=tref is not None, nx=len(plant_state_names(plant)))
        Q = np.transpose(rec[:, :, lay["q"]], (1, 2, 0))
        U = np.transpose(rec[:, :, lay["u"]], (1, 2, 0))
    return BatchResult(metrics=metrics, diverged=diverged, diverged_at=diverged_at,
                       stable=_stable(laws),
                       t=t if record else None, q=Q, tau=U, info={"N": N, "steps": steps, "dt": dt})


def _stable(laws: list[Controller]) -> BoolArray:
    """Each point's :meth:`~lapgrasp.controllers.Controller.stable`: its error loops' poles, in one eigvals a shape.

    The same verdict as each law's own (every pole in the open left half-plane), computed for all the
    points' loops of one size at once: point by point it was a third of a short batch's time.
    """
    stable = np.ones(len(laws), dtype=bool)
    by_shape: dict[tuple[int, ...], tuple[list[int], list[FloatArray]]] = {}
    for j, law in enumerate(laws):
        for loop_ in law.error_loops():
            points, matrices = by_shape.setdefault(loop_.A.shape, ([], []))
            points.append(j)
            matrices.append(loop_.A)
    for points, matrices in by_shape.values():
        decays = np.all(np.linalg.eigvals(np.array(matrices)).real < 0, axis=1)
        np.logical_and.at(stable, np.array(points), decays)
    return stable


def _point_plants(plant: tuple[Component, ...], per_point: Mapping[tuple[int, str], FloatArray],
                  N: int) -> list[tuple[Component, ...]]:
    """Each point's plant: its components with the point's values (keyed by component and key), validated."""
    if not per_point:
        return [plant] * N
    out = []
    for j in range(N):
        values: dict[int, dict[str, Any]] = {}
        for (i, key), value in per_point.items():
            values.setdefault(i, {})[key] = float(value[0, j]) if np.ndim(_plant_value(plant, (i, key))) == 0 \
                else value[:, j]
        out.append(tuple(c.at_point(values[i]) if i in values else c for i, c in enumerate(plant)))
    return out


def _plant_value(plant: tuple[Component, ...], where: tuple[int, str]) -> Any:
    """The template plant's value of a key a batch varies: component ``where[0]``'s field ``where[1]``."""
    return getattr(plant[where[0]], where[1])


def _point_controllers(robot: Robot, template: Controller, per_point: Mapping[str, FloatArray],
                       N: int) -> list[Controller]:
    """Each point's controller: the template's law with the point's values (``model_scale``: the plant scaled)."""
    scales = per_point.get("model_scale")
    if scales is not None and np.any(scales <= 0):
        raise SimulationError("model_scale must be > 0 at every point")
    models: dict[float, Robot] = {}
    laws = []
    for j in range(N):
        values = {key: (value[0, j] if value.shape[0] == 1 and not template.entries(key) else value[:, j])
                  for key, value in per_point.items() if key != "model_scale"}
        model = template.robot
        if scales is not None:
            s = float(scales[0, j])
            if s not in models:
                models[s] = robot if s == 1.0 else robot.scaled(s)
            model = models[s]
        laws.append(template.at_point(model, values) if values or scales is not None else template)
    if {law.nz for law in laws} - {template.nz}:
        raise ControllerError("the points' laws have states of different sizes; vary keys that keep it")
    return laws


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
                    n: int, N: int, dt: float, steps: int) -> tuple[FloatArray, int | None]:
    """The plant's parameters per point once it holds its payload (its own without one), and the grasp's sample."""
    if payload is None:
        return np.tile(theta, (N, 1)), None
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
