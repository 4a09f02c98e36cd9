"""The trocar: a remote centre of motion (RCM) that the instrument's shaft must pass through.

In laparoscopy the instrument enters the abdomen through a trocar in its wall,
and every motion pivots about that point. The instrument axis is the line from
the ``shaft`` frame's origin ``p_s`` to the ``wrist_pitch`` joint's origin ``p_w``;
the RCM error is the distance from the trocar point ``p_t`` to that line,
``|(I - u u^T)(p_t - p_s)|`` with ``u = (p_w - p_s) / |p_w - p_s|``, and the insertion
depth is how far the wrist is past the trocar along the axis, ``u . (p_w - p_t)``.

:func:`solve_ik` puts the tip at a point with the shaft through the trocar
(the initial configuration of a task-space run); :func:`joint_path` resolves a
whole task path into joint space (the joint-space baseline's reference, and
the check that a path stays reachable and within the joint limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import pinocchio as pin

from .exceptions import TrocarError

if TYPE_CHECKING:
    from ._typing import FloatArray
    from .controllers.base import Controller
    from .model import Robot
    from .references import Sampled

#: The frames that carry the instrument axis, as the task-space law reads them: its start, and the wrist.
AXIS_FRAMES = ("shaft", "wrist_pitch")


def frame_points(robot: Robot, q: np.ndarray, frames: tuple[str, ...]) -> tuple[np.ndarray, ...]:
    """The world positions [m] of ``frames`` per configuration, each ``(T, 3)``: one kinematics pass.

    Args:
        robot: The model that has the frames.
        q: One configuration ``(nq,)`` or one per row ``(T, nq)`` [rad].
        frames: The frames' names.
    """
    qs = np.atleast_2d(np.asarray(q, float))
    ids = [robot.frame_id(f) for f in frames]
    data = robot.model.createData()
    out = np.empty((len(ids), len(qs), 3))
    for k, qk in enumerate(qs):
        pin.framesForwardKinematics(robot.model, data, qk)
        for i, fid in enumerate(ids):
            out[i, k] = data.oMf[fid].translation
    return tuple(out)


def axis_points(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The instrument axis' two points ``(p_s, p_w)`` [m] per configuration, each ``(T, 3)``.

    Args:
        robot: The arm and instrument, with the frames of :data:`AXIS_FRAMES`.
        q: One configuration ``(nq,)`` or one per row ``(T, nq)`` [rad].
    """
    ps, pw = frame_points(robot, q, AXIS_FRAMES)
    return ps, pw


def distance_to_axis(ps: np.ndarray, pw: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The distance [m] from ``point`` to the line through ``ps`` and ``pw``, per sample ``(T,)``.

    Args:
        ps: One point of the line per sample, ``(T, 3)`` [m].
        pw: Another point of the line per sample, ``(T, 3)`` [m].
        point: The point ``(3,)`` [m].
    """
    u = (pw - ps) / np.linalg.norm(pw - ps, axis=1, keepdims=True)
    r = np.asarray(point, float) - ps
    return cast("FloatArray", np.linalg.norm(r - np.sum(r * u, axis=1, keepdims=True) * u, axis=1))


def rcm_error(robot: Robot, q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The distance [m] from the trocar ``point`` to the instrument axis, per configuration ``(T,)``.

    Args:
        robot: The arm and instrument, with the frames of :data:`AXIS_FRAMES`.
        q: One configuration ``(nq,)`` or one per row ``(T, nq)`` [rad].
        point: The trocar point ``(3,)`` [m].
    """
    return distance_to_axis(*axis_points(robot, q), point)


def insertion_depth(robot: Robot, q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """How far the wrist is past the trocar along the instrument axis [m], per configuration ``(T,)``.

    Args:
        robot: The arm and instrument, with the frames of :data:`AXIS_FRAMES`.
        q: One configuration ``(nq,)`` or one per row ``(T, nq)`` [rad].
        point: The trocar point ``(3,)`` [m].
    """
    ps, pw = axis_points(robot, q)
    u = (pw - ps) / np.linalg.norm(pw - ps, axis=1, keepdims=True)
    return cast("FloatArray", np.sum((pw - np.asarray(point, float)) * u, axis=1))


@dataclass(frozen=True)
class IKSolution:
    """A configuration from :func:`solve_ik` and how well it meets the targets.

    Attributes:
        q: The configuration [rad].
        iterations: Gauss-Newton steps taken.
        tip_error, rcm_error: The remaining tip distance and RCM error [m].
    """

    q: np.ndarray
    iterations: int
    tip_error: float
    rcm_error: float


def solve_ik(robot: Robot, tip: np.ndarray, trocar: np.ndarray | None, q_guess: np.ndarray,
             tip_frame: str = "tip", tol: float = 1e-10, max_iterations: int = 200,
             damping: float = 1e-6, posture_weight: float = 1e-3) -> IKSolution:
    """A configuration with the tip frame at ``tip`` and the instrument axis through ``trocar``.

    Damped Gauss-Newton on the stacked residual (the tip's position error and the RCM error's two
    lateral components, the rows of :mod:`lapgrasp.controllers.task_space`), with a small pull towards
    ``q_guess`` in the null space, clipped to the joint limits at every step.

    Args:
        robot: The arm and instrument.
        tip: The tip's target position [m].
        trocar: The trocar point [m] (``None``: the tip alone).
        q_guess: Where to start, and the posture the redundancy stays near [rad].
        tip_frame: The frame that is to reach ``tip``.
        tol: The residual [m] to reach.
        max_iterations: The most Gauss-Newton steps to take.
        damping: The least squares' mu.
        posture_weight: The null-space pull towards ``q_guess``.

    Raises:
        TrocarError: no configuration within the joint limits meets the targets to ``tol`` (it names
            the residual left), or the configuration is not finite.
    """
    model = robot.model
    data = model.createData()
    q = robot.check_configuration(q_guess, "q_guess").copy()
    q_home = q.copy()
    fid = robot.frame_id(tip_frame)
    s, w = (robot.frame_id(AXIS_FRAMES[0]), robot.frame_id(AXIS_FRAMES[1])) if trocar is not None else (fid, fid)
    target = np.asarray(tip, float)
    lo, hi = robot.lower, robot.upper
    for it in range(max_iterations + 1):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rows = [pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]]
        res = [target - data.oMf[fid].translation]
        if trocar is not None:
            ps, pw = data.oMf[s].translation, data.oMf[w].translation
            length = np.linalg.norm(pw - ps)
            u = (pw - ps) / length
            lam = u @ (trocar - ps)
            Js = pin.getFrameJacobian(model, data, s, pin.LOCAL_WORLD_ALIGNED)[:3]
            Jw = pin.getFrameJacobian(model, data, w, pin.LOCAL_WORLD_ALIGNED)[:3]
            B = _perpendicular(u)
            rows.append(B.T @ (Js + lam / length * (Jw - Js)))
            res.append(B.T @ (trocar - ps - lam * u))
        A, r = np.vstack(rows), np.concatenate(res)
        err_tip = float(np.linalg.norm(res[0]))
        err_rcm = float(np.linalg.norm(res[1])) if trocar is not None else 0.0
        if max(err_tip, err_rcm) <= tol:
            return IKSolution(q, it, err_tip, err_rcm)
        if it == max_iterations:
            break
        dq0 = posture_weight * (q_home - q)
        y = np.linalg.solve(A @ A.T + damping**2 * np.eye(len(r)), r - A @ dq0)
        q = np.clip(q + dq0 + A.T @ y, lo, hi)
        if not np.all(np.isfinite(q)):
            raise TrocarError("the inverse kinematics diverged; start from another q_guess")
    raise TrocarError(f"no configuration within the joint limits puts the tip at {np.round(target, 4).tolist()} m "
                      + (f"with the shaft through the trocar at {np.round(trocar, 4).tolist()} m " if trocar is not None
                         else "")
                      + f"(after {max_iterations} steps the tip is {err_tip * 1e3:.3g} mm off and the RCM "
                      f"{err_rcm * 1e3:.3g} mm off); move the target or the trocar, or start from another q_guess")


def _perpendicular(u: np.ndarray) -> np.ndarray:
    """Two unit columns perpendicular to the unit vector ``u``, as the task-space law builds them."""
    k = int(np.argmin(np.abs(u)))
    b1 = np.cross(u, np.eye(3)[k])
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(u, b1)])


#: The task error [m] beyond which a resolved path counts as having left the reachable set.
REACH_TOLERANCE = 1e-4


def joint_path(controller: Controller, q0: np.ndarray, duration: float, dt: float,
               trocar: np.ndarray | None = None, tolerance: float = REACH_TOLERANCE) -> Sampled:
    """The task path of a task-space ``controller`` resolved into joint space, checked.

    The result is a :class:`lapgrasp.references.Sampled` reference at ``dt / 2`` (every sample and
    midpoint of a run at ``dt``).

    The resolution is the controller's own law on its own model, without disturbance, from ``q0`` at
    rest: on an exact model the plant's acceleration is the law's, so the joints follow the second-order
    closed-loop inverse kinematics of the stacked task (tip, RCM, posture in the null space) exactly.
    The joint-space baseline tracks this reference, so it asks for the same path.

    Args:
        controller: A task-space controller (its ``task_frames``, the tip first), its path and its trocar.
        q0: The initial configuration [rad], at rest.
        duration: How long the path runs [s].
        dt: The control period [s] of the run the reference is for.
        trocar: Unused: the trocar is the controller's ``rcm``.
        tolerance: The tip or RCM error [m] beyond which the path counts as unreachable.

    Raises:
        TrocarError: the path leaves the joint limits (naming the time and the joint), or leaves the
            reachable set through the trocar (the tip or RCM error exceeds ``tolerance`` [m], naming the time).
    """
    from .disturbances import ToolForce
    from .references import Constant
    from .simulation import simulate

    robot = controller.robot
    q0 = robot.check_configuration(q0, "q0")
    from .exceptions import SimulationDiverged
    from .results import SimulationResult

    # no force, at the tip: the loop compiled for a run with a tool force at the tip serves this one too
    try:
        tip = robot.model.frames[controller.task_frames[0]].name
        res = simulate(robot, controller, Constant(q0), ToolForce([0.0, 0.0, 0.0], tip),
                       duration=duration, dt=dt / 2, q0=q0, v0=np.zeros(robot.nv))
    except SimulationDiverged as e:  # past a singularity: its samples until then say where it went wrong
        assert isinstance(e.result, SimulationResult)  # simulate's partial run
        res = e.result
    lo, hi = robot.lower, robot.upper
    out = (res.q < lo - 1e-12) | (res.q > hi + 1e-12)
    tip_error = np.linalg.norm(res.tip - res.tip_ref, axis=1)
    rcm = res.rcm_error if res.rcm_error is not None else np.zeros_like(tip_error)
    lost = (tip_error > tolerance) | (rcm > tolerance)
    if not res.completed:  # it diverged after its last sample
        lost[-1] = True
    k_limit = int(np.flatnonzero(out.any(axis=1))[0]) if out.any() else len(res.t)
    k_lost = int(np.flatnonzero(lost)[0]) if lost.any() else len(res.t)
    if k_lost < k_limit:  # whichever comes first
        k = k_lost
        raise TrocarError(f"the path leaves the reachable set through the trocar at t = {res.t[k]:.4g} s: the "
                          f"tip is {tip_error[k] * 1e3:.3g} mm and the RCM {rcm[k] * 1e3:.3g} mm off (more than "
                          f"{tolerance * 1e3:g} mm); move the path or the trocar")
    if k_limit < len(res.t):
        k = k_limit
        j = int(np.flatnonzero(out[k])[0])
        side, limit = ("lower", lo[j]) if res.q[k, j] < lo[j] else ("upper", hi[j])
        raise TrocarError(f"the path takes joint {robot.joint_names[j]!r} past its {side} limit {limit:.4g} at "
                          f"t = {res.t[k]:.4g} s (to {res.q[k, j]:.4g}); move the path, the trocar or the initial "
                          "posture")
    from .references import Sampled

    return Sampled(res.t, res.q, res.v, res.a)
