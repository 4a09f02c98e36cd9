"""Many closed loops of one plant, advanced together.

N simulations share a plant and a controller law and differ in their gains,
disturbance magnitude, reference amplitude and frequency, and model error.
Their states are ``(n, N)`` arrays; each integrator stage makes one
``rneaInParallel`` call for the N controllers and one ``abaInParallel`` call
for the N plants (Pinocchio, over a ``ModelPool``), and the controller law is
the same :class:`~lapgrasp.controllers.Law` the single simulation uses,
evaluated by numpy on the whole batch.

Model error is a scale ``s`` of every inertial parameter of the controller's
model (masses, first moments, inertias and the armature, as
:meth:`lapgrasp.model.Robot.scaled` does). RNEA is linear in those parameters,
so the controller's torque is ``s * rnea(q, v, a)`` and one pool serves every
point.

Metrics are accumulated as the run goes (the trajectories of 10,000 points
would not fit in memory); ``record=True`` keeps the trajectories too, for tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .controllers import CONTROLLERS, Controller, ControllerError
from .disturbances import Disturbance, NoDisturbance
from .model import Robot
from .references import Reference, Sinusoid
from .simulation import INTEGRATORS, SimulationError, _control_ratio, _steps

#: Metric names of :class:`BatchResult`, in the order of the study table.
METRICS = ("rms_error", "max_error", "error_after_settling", "rejection_time", "control_energy", "peak_torque",
           "saturated_fraction")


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
    controller_type: str | type[Controller],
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
    integrator: str = "euler",
    control_dt: float | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    saturate: bool = False,
    band: float = 1e-3,
    t_settle: float | None = None,
    threads: int = 1,
    record: bool = False,
) -> BatchResult:
    """Simulate N closed loops of ``robot`` at once.

    Args:
        robot: The plant (and, scaled by ``mismatch``, every controller's model).
        controller_type: A controller class or its scenario name (``computed-torque-integral``...).
        kp, kd, ki: Gains, each a scalar, ``(N,)`` per point, ``(n, 1)`` per joint or
            ``(n, N)``; N is the largest last dimension of the per-point arguments.
        reference: Shared by all points; a :class:`~lapgrasp.references.Sinusoid` may be
            varied per point by ``amplitude_scale`` and ``omega`` [rad/s].
        disturbance: The base disturbance, multiplied per point by ``disturbance_scale``.
        mismatch: Scale of the controller's inertial parameters against the plant's, per point.
        integrator, control_dt, q0, v0: As :func:`lapgrasp.simulation.simulate`
            (``q0``/``v0`` shared; default: the reference at t = 0).
        saturate: Clip commands at the robot's effort limits.
        band: Band [rad] of the rejection time; t_settle: start [s] of "after settling"
            (default: the last quarter).
        threads: Threads for Pinocchio's parallel algorithms.
        record: Keep ``q`` and ``tau`` trajectories (memory: ``T x n x N``).

    Raises:
        SimulationError, ControllerError: inconsistent arguments, before any step.
    """
    cls = CONTROLLERS[controller_type] if isinstance(controller_type, str) else controller_type
    if robot.nq != robot.nv:
        raise SimulationError("the batch simulator needs nq == nv")
    if robot.has_mimic_joints:
        raise SimulationError("the batch simulator uses Pinocchio's abaInParallel, which refuses mimic joints; "
                              "lock the jaw")
    if cls.law.momentum:
        raise SimulationError(f"the batch simulator has no parallel Coriolis matrix for {cls.__name__}'s observer; "
                              "run it point by point with lapgrasp.simulate")
    if disturbance is not None and disturbance.frame is not None:
        raise SimulationError("the batch simulator takes joint-torque disturbances, not a tool force; "
                              "run it with lapgrasp.simulate")
    if integrator not in INTEGRATORS:
        raise SimulationError(f"unknown integrator {integrator!r}; choose one of {', '.join(INTEGRATORS)}")
    n = robot.nv
    N = batch_size(kp, kd, ki, disturbance_scale, amplitude_scale, mismatch, omega)
    KP, KD, KI = (_per_point(name, g, n, N) for name, g in (("kp", kp), ("kd", kd), ("ki", ki)))
    if np.any(KP <= 0) or np.any(KD <= 0):
        raise ControllerError("kp and kd must be > 0 at every point")
    if cls.integral and np.any(KI <= 0):
        raise ControllerError("ki must be > 0 at every point with integral action")
    if not cls.integral and np.any(KI != 0):
        raise ControllerError(f"ki given to {cls.__name__}, which has no integral action")
    stable = np.all((KD * KP > KI) if cls.integral else np.ones((n, N), bool), axis=0)
    scale_d = _per_point("disturbance_scale", disturbance_scale, n, N)[0]
    s = _per_point("mismatch", mismatch, n, N)[0]
    if np.any(s <= 0):
        raise SimulationError("mismatch must be > 0 at every point")
    reference = reference if reference is not None else Sinusoid(0.0, n=n)
    disturbance = disturbance or NoDisturbance()
    if reference.n != n:
        raise SimulationError(f"the reference has {reference.n} joints; the plant has {n}")
    steps = _steps(duration, dt)
    ratio = _control_ratio(control_dt, dt)
    rk4 = integrator == "rk4"
    law = cls.law
    t = np.arange(steps + 1) * dt
    t_settle = t[0] + 0.75 * duration if t_settle is None else t_settle

    # the reference: per point for a sinusoid, else shared and precomputed
    per_point_ref = isinstance(reference, Sinusoid)
    if per_point_ref:
        A = reference.amplitude[:, None] * _per_point("amplitude_scale", amplitude_scale, n, N)
        W = _per_point("omega", reference.omega[:, None] if omega is None else omega, n, N)
        phase, offset = reference.phase[:, None], reference.offset[:, None]

        def ref_at(tk: float):
            arg = W * tk + phase
            sn, cs = np.sin(arg), np.cos(arg)
            return offset + A * sn, A * W * cs, -A * W * W * sn
    else:
        if np.any(np.asarray(amplitude_scale) != 1.0) or omega is not None:
            raise SimulationError("amplitude_scale and omega vary a Sinusoid reference only")
        grid = reference(t)
        mid = reference(t[:-1] + dt / 2) if rk4 else None

        def ref_at(tk: float):  # only called on the grid or at mid-steps
            k = int(round(tk / dt * 2))
            src, i = (grid, k // 2) if k % 2 == 0 else (mid, k // 2)
            return tuple(x[i][:, None] for x in src)
    d_grid = disturbance.torques(t, n)
    d_mid = disturbance.torques(t[:-1] + dt / 2, n) if rk4 else None

    pool = pin.ModelPool(robot.model, max(threads, 1))
    limit = robot.effort_limit[:, None] if saturate else None
    if saturate and not np.all(np.isfinite(limit)):
        raise ControllerError("saturate=True needs finite effort limits")
    damping = np.asarray(robot.model.damping)[:, None]
    friction = np.asarray(robot.model.friction)[:, None]
    lossy = bool(np.any(damping) or np.any(friction))
    from .model import FRICTION_VELOCITY_SCALE

    codes = {key: compile(expr, f"<batch {key}>", "eval")
             for key in ("a_ref", "u", "zdot", "zdot_mass") if (expr := getattr(law, key)) is not None}
    zeros = np.zeros((n, N), order="F")

    def rnea(q, v, a):  # eigenpy returns a one-column result as a vector: keep (n, N)
        return pin.rneaInParallel(threads, pool, q, v, a).reshape(n, N, order="F")

    def controller(q, v, z, qd, vd, ad):
        env = {"q": q, "v": v, "z": z, "qd": qd, "vd": vd, "ad": ad, "kp": KP, "kd": KD, "ki": KI}
        a_ref = np.asfortranarray(eval(codes["a_ref"], env))  # noqa: S307
        env["tau"] = s * rnea(q, v, a_ref)
        u = eval(codes["u"], env)  # noqa: S307
        if limit is not None:
            u = np.clip(u, -limit, limit)
        if "zdot" in codes:
            zdot = eval(codes["zdot"], env)  # noqa: S307
        elif "zdot_mass" in codes:  # M(q) x = rnea(q, 0, x) - rnea(q, 0, 0), scaled like the model
            x = np.asfortranarray(eval(codes["zdot_mass"], env))  # noqa: S307
            zdot = s * (rnea(q, zeros, x) - rnea(q, zeros, zeros))
        else:
            zdot = z
        return u, zdot

    def plant(q, v, tau):
        if lossy:
            tau = tau - damping * v - friction * np.tanh(v / FRICTION_VELOCITY_SCALE)
        return pin.abaInParallel(threads, pool, q, v, np.asfortranarray(tau)).reshape(n, N, order="F")

    continuous = ratio == 0

    def stage(qs, vs, zs, ref, dist, held):
        """Accelerations (and integral rates) at an RK4 stage; a sampled controller's command is held."""
        us, zds = controller(qs, vs, zs, *ref) if continuous else (held, None)
        return plant(qs, vs, us + dist), zds

    qd0, vd0, _ = ref_at(0.0)
    q = np.asfortranarray(np.broadcast_to(qd0 if q0 is None else np.asarray(q0, float)[:, None], (n, N)))
    v = np.asfortranarray(np.broadcast_to(vd0 if v0 is None else np.asarray(v0, float)[:, None], (n, N)))
    z = np.zeros((n, N), order="F") if cls.integral else np.zeros((0, N))

    sq_err = np.zeros(N)
    max_err = np.zeros(N)
    settled = np.zeros(N)
    last_out = np.full(N, -1, dtype=np.int64)
    energy = np.zeros(N)
    peak = np.zeros(N)
    saturated = np.zeros(N)
    prev_u2 = None
    diverged_at = np.full(N, np.nan)
    Q = np.empty((steps + 1, n, N)) if record else None
    U = np.empty((steps + 1, n, N)) if record else None
    u = np.zeros((n, N), order="F")
    zdot = z
    hc = dt * max(ratio, 1)
    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            tk = t[k]
            qd, vd, ad = ref_at(tk)
            d = d_grid[k][:, None] * scale_d
            if ratio == 0:
                u, zdot = controller(q, v, z, qd, vd, ad)
            elif k % ratio == 0:
                u, zdot = controller(q, v, z, qd, vd, ad)
                z = z + hc * zdot
            a = plant(q, v, u + d)
            # metrics of sample k
            e = qd - q
            e_abs = np.max(np.abs(e), axis=0)
            sq_err += np.sum(e * e, axis=0)
            np.maximum(max_err, e_abs, out=max_err)
            if tk >= t_settle:
                np.maximum(settled, e_abs, out=settled)
            last_out[e_abs > band] = k
            u2 = np.sum(u * u, axis=0)
            if prev_u2 is not None:
                energy += 0.5 * dt * (prev_u2 + u2)
            prev_u2 = u2
            np.maximum(peak, np.max(np.abs(u), axis=0), out=peak)
            if limit is not None:
                saturated += np.any(np.abs(u) >= limit * (1 - 1e-12), axis=0)
            if record:
                Q[k], U[k] = q, u
            bad = ~np.isfinite(e_abs) & np.isnan(diverged_at)
            if bad.any():
                diverged_at[bad] = tk
            if k == steps:
                break
            if not rk4:
                v = v + dt * a
                q = q + dt * v
                if ratio == 0 and cls.integral:
                    z = z + dt * zdot
                continue
            h2 = dt / 2
            mid_ref, next_ref = ref_at(tk + h2), ref_at(t[k + 1])
            dm = d_mid[k][:, None] * scale_d
            dn = d_grid[k + 1][:, None] * scale_d
            q2, v2 = q + h2 * v, v + h2 * a
            a2, zd2 = stage(q2, v2, z + h2 * zdot if continuous else z, mid_ref, dm, u)
            q3, v3 = q + h2 * v2, v + h2 * a2
            a3, zd3 = stage(q3, v3, z + h2 * zd2 if continuous else z, mid_ref, dm, u)
            q4, v4 = q + dt * v3, v + dt * a3
            a4, zd4 = stage(q4, v4, z + dt * zd3 if continuous else z, next_ref, dn, u)
            if continuous and cls.integral:
                z = z + dt / 6 * (zdot + zd4) + dt / 3 * (zd2 + zd3)
            q = q + dt / 6 * (v + v4) + dt / 3 * (v2 + v3)
            v = v + dt / 6 * (a + a4) + dt / 3 * (a2 + a3)

    samples = steps + 1
    diverged = ~np.isnan(diverged_at)
    rejection = np.where(last_out < 0, t[0], np.where(last_out + 1 < samples, t[np.minimum(last_out + 1, steps)],
                                                      math.inf))
    metrics = {
        "rms_error": np.sqrt(sq_err / (samples * n)),
        "max_error": max_err,
        "error_after_settling": settled,
        "rejection_time": rejection,
        "control_energy": energy,
        "peak_torque": peak,
        "saturated_fraction": saturated / samples,
    }
    for key in metrics:
        metrics[key] = np.where(diverged, np.nan, metrics[key])
    return BatchResult(metrics=metrics, diverged=diverged, diverged_at=diverged_at, stable=stable,
                       t=t if record else None, q=Q, tau=U, info={"N": N, "steps": steps, "dt": dt})
