"""Identification of inertial parameters from a run, and exciting trajectories for it.

The dynamics are linear in the parameters (Property 2): over a run's samples
``tau_k = Y(q_k, v_k, a_k) theta``, with ``tau`` the torque the plant was
given (the command and the disturbance) and ``theta`` the inertial parameters
and, on a plant with joint losses, its damping and friction
(:func:`lapgrasp.parameters.physical_parameters`). Stacked, the base
columns give a least-squares problem ``W theta_b = tau`` whose condition number
measures how well the run excites the parameters (persistent excitation).

- :func:`identify` estimates the base parameters of the whole robot, or, with
  ``frame``, the base parameters of a payload held by that frame on top of the
  known robot (``tau - rnea(q, v, a) = Y_F pi_F``).
- :func:`exciting_trajectory` designs a :class:`lapgrasp.references.Fourier`
  excitation whose regressor has a small condition number within the joint limits.
- :class:`Identification` holds the estimates beside the URDF's values, their
  standard errors and the residuals; :meth:`Identification.save` writes them as
  strict JSON, and ``[controller] model = "identified:FILE"`` runs a controller on
  them (:func:`identified_model`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pinocchio as pin

from ._io import read_json_text, strict_json
from .codegen import PER_BODY
from .exceptions import IdentificationError, LapgraspError, LimitExceeded
from .parameters import (
    BODY_PARAMETERS,
    BaseParameters,
    Payload,
    model_with_parameters,
    physical_parameters,
    stacked_regressor,
)
from .references import Fourier

if TYPE_CHECKING:
    from ._typing import FloatArray
    from .model import Robot
    from .results import SimulationResult

#: A run whose base regressor has a larger condition number does not identify the parameters.
MAX_CONDITION = 1e5


@dataclass(frozen=True)
class Identification:
    """Least-squares base parameters from a run, beside the truth.

    Attributes:
        names: A readable name per base parameter.
        estimate: The estimates.
        truth: The URDF's base parameters (with the run's payload, if any), or ``None`` when unknown.
        std: Standard errors of the estimates (from the residual variance).
        residual_rms: RMS residual torque per joint [N m].
        condition: Condition number of the stacked base regressor.
        samples: Samples used.
        start, stop: Times of the first and last sample used [s].
        frame: ``None`` for the whole robot's parameters, else the frame whose payload was identified.
        index, beta: The base parameters' columns (:class:`~lapgrasp.parameters.BaseParameters`).
        robot: What the run's sidecar named (source, joints, args, q_locked), so the model can be rebuilt.
    """

    names: tuple[str, ...]
    estimate: np.ndarray
    truth: np.ndarray | None
    std: np.ndarray
    residual_rms: np.ndarray
    condition: float
    samples: int
    start: float
    stop: float
    frame: str | None
    index: np.ndarray
    beta: np.ndarray
    robot: dict[str, Any] = field(default_factory=dict)

    @property
    def relative_error(self) -> np.ndarray | None:
        """``|estimate - truth| / max(|truth|, 1e-3 max |truth|)`` per base parameter (``None``: no truth).

        Relative to the parameter itself, or, for one that is (nearly) zero, to a thousandth of the largest.
        """
        if self.truth is None:
            return None
        scale = np.maximum(np.abs(self.truth), 1e-3 * np.abs(self.truth).max())
        return cast("FloatArray", np.abs(self.estimate - self.truth) / scale)

    @property
    def error_norm(self) -> float | None:
        """``||estimate - truth|| / ||truth||``, the whole vector's relative error."""
        if self.truth is None:
            return None
        return float(np.linalg.norm(self.estimate - self.truth) / np.linalg.norm(self.truth))

    def table(self) -> str:
        """A Markdown table: name, estimate, truth (the URDF's, with the run's payload), relative error, std. error."""
        rel = self.relative_error
        head = "| base parameter | estimate | truth | relative error | std. error |\n|---|---|---|---|---|"
        rows = []
        for i, name in enumerate(self.names):
            truth = "" if self.truth is None else f"{self.truth[i]:.9g}"
            err = "" if rel is None else f"{rel[i]:.2e}"
            rows.append(f"| {name} | {self.estimate[i]:.9g} | {truth} | {err} | {self.std[i]:.2e} |")
        return "\n".join([head, *rows])

    def to_dict(self) -> dict[str, Any]:
        """Its fields as JSON data (lists and numbers), as ``identified.json`` stores them."""
        return {"kind": "lapgrasp-identification", "frame": self.frame, "names": list(self.names),
                "estimate": self.estimate.tolist(), "truth": None if self.truth is None else self.truth.tolist(),
                "std": self.std.tolist(), "residual_rms": self.residual_rms.tolist(), "condition": self.condition,
                "samples": self.samples, "start": self.start, "stop": self.stop, "index": self.index.tolist(),
                "beta": self.beta.tolist(), "robot": self.robot}

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write ``identified.json`` (strict JSON) and ``identified.md`` (the table) into ``out_dir``.

        Args:
            out_dir: The directory (made if missing).

        Both or neither (:func:`lapgrasp._io.write_together`): a failure leaves the previous pair as it was.

        Returns:
            The two files' paths.

        Raises:
            OutputError: a file could not be written (named); neither was replaced.
        """
        from ._io import atomic_write_text, write_together

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        js, md = out / "identified.json", out / "identified.md"
        what = "the whole robot" if self.frame is None else f"the payload held by frame {self.frame!r}"
        with write_together():
            atomic_write_text(js, strict_json(self.to_dict(), indent=2) + "\n")
            atomic_write_text(md, f"# Identified base parameters of {what}\n\n"
                                  f"{self.samples} samples over [{self.start:g}, {self.stop:g}] s; condition number "
                                  f"{self.condition:.4g}; residual RMS "
                                  f"{np.array2string(self.residual_rms, precision=3)} N m.\n\n{self.table()}\n")
        return [js, md]

    @classmethod
    def load(cls, path: str | Path) -> Identification:
        """Read ``identified.json`` back, as data (numbers and names only).

        Args:
            path: The file.

        Raises:
            IdentificationError: not a file written by :meth:`save`, or edited into something else.
            LimitExceeded: a file over ``max_json_bytes``, refused before it is parsed.
        """
        path = Path(path)
        try:
            doc = json.loads(read_json_text(path),  # sized first (lapgrasp.limits: max_json_bytes)
                             parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"non-JSON constant {c}")))
        except LimitExceeded:  # a ValueError too: said as it is
            raise
        except (OSError, ValueError, RecursionError) as e:
            raise IdentificationError(f"{path}: cannot read an identification: {e}") from e
        if not isinstance(doc, dict) or doc.get("kind") != "lapgrasp-identification":
            raise IdentificationError(f"{path}: not written by `lapgrasp identify` (no kind 'lapgrasp-identification')")

        def numbers(key: str, ndim: int = 1) -> FloatArray:
            value = doc.get(key)
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as e:
                raise IdentificationError(f"{path}: {key} must be numbers") from e
            if arr.ndim != ndim or not np.all(np.isfinite(arr)):
                raise IdentificationError(f"{path}: {key} must be a {ndim}-D array of finite numbers")
            return arr

        try:
            est = numbers("estimate")
            index_f = numbers("index")
            if not np.all(index_f == np.round(index_f)) or np.any(index_f < 0) or \
                    np.unique(index_f).size != index_f.size:
                raise IdentificationError(f"{path}: index must be distinct whole numbers >= 0")
            index = index_f.astype(np.int64)
            names = doc.get("names")
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names) or \
                    len(names) != est.size or index.size != est.size:
                raise IdentificationError(f"{path}: names, index and estimate need one entry per base parameter")
            beta = numbers("beta", 2) if doc.get("beta") else np.zeros((est.size, 0))
            std, rms = numbers("std"), numbers("residual_rms")
            truth = None if doc.get("truth") is None else numbers("truth")
            if beta.shape[0] != est.size or std.size != est.size or (truth is not None and truth.size != est.size):
                raise IdentificationError(f"{path}: beta, std and truth need one row per base parameter")
            frame = doc.get("frame")
            if frame is not None and not isinstance(frame, str):
                raise IdentificationError(f"{path}: frame must be a frame name or null")
            robot_doc = doc.get("robot")
            robot: dict[str, Any] = robot_doc if isinstance(robot_doc, dict) else {}
            scalars = [doc.get(k, d) for k, d in (("condition", math.nan), ("samples", 0), ("start", 0.0),
                                                  ("stop", 0.0))]
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in scalars):
                raise IdentificationError(f"{path}: condition, samples, start and stop must be numbers")
        except IdentificationError:
            raise
        except (TypeError, ValueError) as e:  # a shape numpy cannot make an array of
            raise IdentificationError(f"{path}: malformed identification ({e})") from e
        return cls(tuple(names), est, truth, std, rms, float(scalars[0]), int(scalars[1]), float(scalars[2]),
                   float(scalars[3]), frame, index, beta, robot)


def _frame_map(model: pin.Model, frame: str) -> tuple[int, np.ndarray]:
    """``(joint, X)``: a payload's 10 parameters ``pi_F`` in ``frame`` add ``X @ pi_F`` to that joint's body."""
    if not model.existFrame(frame):
        from .exceptions import FrameNotFound

        raise FrameNotFound(frame, [f.name for f in model.frames])
    f = model.frames[model.getFrameId(frame)]
    joint = f.parentJoint if hasattr(f, "parentJoint") else f.parent
    if joint == 0:
        raise IdentificationError(f"frame {frame!r} is fixed to the world: no joint feels what it holds")
    # the map of dynamic parameters under a placement is linear: columns from differences about a valid inertia
    base = np.array([1.0, 0, 0, 0, 1.0, 0, 1.0, 0, 0, 1.0])

    def moved(pi: np.ndarray) -> FloatArray:
        return cast("FloatArray", f.placement.act(pin.Inertia.FromDynamicParameters(pi)).toDynamicParameters())

    X = np.column_stack([moved(base + e) - moved(base) for e in np.eye(PER_BODY)])
    return joint, X


def _window(t: np.ndarray, start: float | None, stop: float | None) -> np.ndarray:
    lo = t[0] if start is None else start
    hi = t[-1] if stop is None else stop
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise IdentificationError(f"the window [{lo:g}, {hi:g}] s is empty; give start < stop within the run")
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def identify(robot: Robot, t: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, tau: np.ndarray, *,
             frame: str | None = None, start: float | None = None, stop: float | None = None,
             truth_theta: np.ndarray | None = None, truth_payload: Payload | None = None,
             max_condition: float = MAX_CONDITION, base: BaseParameters | None = None) -> Identification:
    """Least-squares base parameters from samples ``(T, n)`` of a run.

    Args:
        robot: The robot that ran (its structure; its parameters are the truth unless ``truth_theta``).
        t: Time [s], ``(T,)``.
        q: Position [rad].
        v: Velocity [rad/s].
        a: The plant's acceleration [rad/s^2].
        tau: The joint torque the plant was given (command + disturbance) [N m]; its joint losses are
            parameters (on a robot that has any), or, with ``frame``, known.
        frame: Identify only the payload this frame holds, on top of ``robot``'s known parameters.
        start: The start of the window of samples used [s] (default: the run's).
        stop: The end of the window [s] (default: the run's).
        truth_theta: The plant's :func:`~lapgrasp.parameters.physical_parameters` (default the robot's):
            the truth beside the estimates.
        truth_payload: With ``frame``: the payload the run held, the truth for its estimates.
        max_condition: Refuse a run whose base regressor is worse conditioned than this.
        base: The robot's base parameters (default computed from its model).

    Raises:
        IdentificationError: too few samples, a non-exciting run (naming the condition number), a bad window.
    """
    t = np.asarray(t, float)
    q, v, a, tau = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a, tau))
    if not (q.shape == v.shape == a.shape == tau.shape and q.shape[0] == t.size and q.shape[1] == robot.nv):
        raise IdentificationError(f"t, q, v, a, tau must be {t.size} samples of the robot's {robot.nv} joints")
    keep = _window(t, start, stop)
    if not keep.any():
        lo, hi = (t[0] if start is None else start), (t[-1] if stop is None else stop)
        raise IdentificationError(f"the window [{lo:g}, {hi:g}] s holds no sample of the run "
                                  f"([{t[0]:g}, {t[-1]:g}] s)")
    t, q, v, a, tau = (x[keep] for x in (t, q, v, a, tau))
    model, data = robot.model, robot.model.createData()
    if frame is None:
        base = base if base is not None else BaseParameters.of(model)
        W = stacked_regressor(model, q, v, a, base.index)
        y = tau.ravel()
        names, index, beta = base.names, base.index, base.beta
        theta = physical_parameters(model) if truth_theta is None else np.asarray(truth_theta, float)
        truth = base.base(theta)
    else:
        joint, X = _frame_map(model, frame)
        cols = slice(PER_BODY * (joint - 1), PER_BODY * joint)
        W_full = (stacked_regressor(model, q, v, a, cols).reshape(-1, robot.nv, PER_BODY) @ X).reshape(-1, PER_BODY)
        # what the known robot takes: its rigid body and its joint losses (passive_torque is their negative)
        known = np.concatenate([pin.rnea(model, data, qk, vk, ak) - robot.passive_torque(vk)
                                for qk, vk, ak in zip(q, v, a, strict=True)])
        y = tau.ravel() - known
        R = np.linalg.qr(W_full, mode="r")
        diag = np.abs(np.diag(R))
        index = np.flatnonzero(diag > 1e-8 * max(diag.max(), 1e-300))
        rest = np.setdiff1d(np.arange(PER_BODY), index)
        beta = np.linalg.lstsq(W_full[:, index], W_full[:, rest], rcond=None)[0] if rest.size else \
            np.zeros((index.size, 0))
        beta[np.abs(beta) < 1e-10] = 0.0
        W = W_full[:, index]
        names = tuple(f"{frame}.{BODY_PARAMETERS[c]}" + "".join(
            f" {beta[b, r]:+.6g} {frame}.{BODY_PARAMETERS[rc]}" for r, rc in enumerate(rest) if beta[b, r] != 0)
            for b, c in enumerate(index))
        truth = None
        if truth_payload is not None:
            pi = pin.Inertia(truth_payload.mass, np.array(truth_payload.com),
                             np.array(truth_payload.inertia)).toDynamicParameters()
            truth = pi[index] + beta @ pi[rest]
    if W.shape[0] < 2 * W.shape[1]:
        raise IdentificationError(f"{q.shape[0]} samples of {robot.nv} joints give {W.shape[0]} equations for "
                                  f"{W.shape[1]} base parameters; use a longer window")
    condition = float(np.linalg.cond(W)) if index.size else math.inf
    if not condition <= max_condition:
        raise IdentificationError(
            f"the run does not excite the parameters: its base regressor's condition number is {condition:.3g} "
            f"(> {max_condition:.3g}); run an exciting trajectory (the shipped scenario grasper-excite, or "
            "lapgrasp.identification.exciting_trajectory)")
    est, *_ = np.linalg.lstsq(W, y, rcond=None)
    resid = y - W @ est
    dof = max(W.shape[0] - W.shape[1], 1)
    sigma2 = float(resid @ resid) / dof
    cov = sigma2 * np.linalg.inv(W.T @ W)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    rms = np.sqrt(np.mean(resid.reshape(-1, robot.nv) ** 2, axis=0))
    desc = robot.description
    info = {"source": desc.source, "joints": robot.joint_names, "args": dict(desc.args),
            "q_locked": robot.q_locked.tolist()}
    return Identification(tuple(names), est, truth, std, rms, condition, int(q.shape[0]), float(t[0]), float(t[-1]),
                          frame, np.asarray(index, np.int64), np.asarray(beta, float), info)


def _run_robot(result: SimulationResult) -> Robot:
    """The plant of a run, or an :class:`IdentificationError` for a result that has none."""
    if result.robot is None:
        raise IdentificationError("the run has no robot to identify (build the result with its robot, or read "
                                  "it back with SimulationResult.from_csv)")
    return result.robot


def identify_result(result: SimulationResult, frame: str | None = None, start: float | None = None,
                    stop: float | None = None, max_condition: float = MAX_CONDITION) -> Identification:
    """:func:`identify` on a :class:`~lapgrasp.results.SimulationResult` (or one read back by ``from_csv``).

    The truth is the plant of the window: with the run's payload (its sidecar's ``payload``) once it is
    held. On a run with a payload the default window starts at the grasp (the plant as the run leaves
    it); one that spans the grasp is refused: the plant's parameters change within it.

    Args:
        result: The run, with its robot and its accelerations.
        frame: Identify only the payload this frame holds (``None``: the whole robot).
        start: The start of the window [s] (default: the run's, or the payload's grasp).
        stop: The end of the window [s] (default: the run's).
        max_condition: Refuse a run whose base regressor is worse conditioned than this.

    Raises:
        IdentificationError: a run without accelerations or a robot, one whose plant had components (a tissue,
            cables), a malformed payload record, a window that spans the grasp, or what :func:`identify` refuses.
    """
    if np.isnan(result.a).any():
        raise IdentificationError("the run holds no accelerations (a CSV from before the a_J columns); "
                                  "run it again with `lapgrasp simulate --out`")
    if result.info.get("plant"):  # tau + d is then not the joints' whole torque (tissue, cables)
        parts = ", ".join(str(c) for c in result.info["plant"])[:120]
        raise IdentificationError(f"the run's plant has components beyond the rigid body ({parts}), whose joint "
                                  "torque the run does not record; identify from a run of the rigid robot alone")
    robot = _run_robot(result)
    payload = result.info.get("payload")
    held = None
    if payload:
        try:
            held = Payload(float(payload["mass"]), tuple(payload["com"]), tuple(map(tuple, payload["inertia"])),
                           str(payload["frame"]), float(payload["t0"]))
        except (KeyError, TypeError, ValueError, LapgraspError) as e:
            raise IdentificationError(f"the run's payload record is malformed: {e}") from e
    t = result.t
    lo = t[0] if start is None else start
    hi = t[-1] if stop is None else stop
    if held is not None and start is None and hi > held.t0 + 1e-12:
        lo = held.t0  # by default the plant as the run leaves it, payload held (and a payload is felt from then)
    truth_theta = None
    truth_payload = None
    if held is not None:
        if abs(hi - held.t0) < 0.5 * result.dt:  # the sample at t0 already holds the payload: stop before it
            hi = held.t0 - 0.5 * result.dt
        if lo < held.t0 - 1e-12 and hi > held.t0 + 1e-12:
            raise IdentificationError(f"the window [{lo:g}, {hi:g}] s spans the payload's grasp at t0 = {held.t0:g}"
                                      f" s: give --stop {held.t0:g} or --start {held.t0:g}")
        if lo >= held.t0 - 1e-12:
            truth_theta = physical_parameters(robot.model, held.theta_with(robot.model)) if frame is None else None
            truth_payload = held if frame == held.frame else None
    tau = result.tau + result.disturbance
    return identify(robot, t, result.q, result.v, result.a, tau, frame=frame, start=lo, stop=hi,
                    truth_theta=truth_theta, truth_payload=truth_payload, max_condition=max_condition)


def identified_model(robot: Robot, path: str | Path) -> Robot:
    """``robot`` with the whole-robot base parameters of ``identified.json``: the controller's model.

    The columns no motion identifies keep the URDF's values (:meth:`BaseParameters.complete`).

    Args:
        robot: The robot whose model to change.
        path: The ``identified.json`` :meth:`Identification.save` wrote.

    Raises:
        IdentificationError: the file is for a payload, for other joints, or for a model with another
            number of parameters.
    """
    ident = Identification.load(path)
    joints = ident.robot.get("joints")
    if joints is not None and list(joints) != robot.joint_names:
        raise IdentificationError(f"{path} identifies joints {joints}; this robot's are {robot.joint_names}")
    if ident.frame is not None:
        raise IdentificationError(f"{path} identifies a payload at frame {ident.frame!r}; a controller model needs "
                                  "the whole robot's (run `lapgrasp identify` without --frame)")
    theta = physical_parameters(robot.model)
    if ident.index.max(initial=-1) >= theta.size or ident.beta.shape[1] != theta.size - ident.index.size:
        raise IdentificationError(f"{path} holds {ident.index.size} base parameters of a model with "
                                  f"{ident.index.size + ident.beta.shape[1]} parameters; this robot has {theta.size}")
    rest = np.setdiff1d(np.arange(theta.size), ident.index)
    full = theta.copy()
    full[ident.index] = ident.estimate - ident.beta @ theta[rest]
    inertial = full[:theta.size - 2 * robot.nv]
    model = model_with_parameters(robot.model, inertial)
    model.damping, model.friction = full[inertial.size:inertial.size + robot.nv], full[inertial.size + robot.nv:]
    return robot.with_model(model)


def exciting_trajectory(robot: Robot, harmonics: int = 4, period: float = 10.0, samples: int = 200,
                        seed: int = 0, iterations: int = 300, margin: float = 0.05,
                        max_velocity: float | None = None) -> tuple[Fourier, float]:
    """A :class:`~lapgrasp.references.Fourier` excitation with a small regressor condition number.

    Minimises the condition number of the base regressor stacked over ``samples`` points of one period
    (Nelder-Mead from a seeded start), with a penalty that keeps the path within the joint limits
    (shrunk by ``margin`` of their range) and, if given, ``|v| <= max_velocity``. The offset is the
    middle of each joint's range (0 for an unbounded joint, which then swings within +-pi/2).

    Args:
        robot: The robot to excite.
        harmonics: The Fourier series' harmonics per joint.
        period: Its period [s].
        samples: The points of one period the condition number is computed over.
        seed: The seed of the start.
        iterations: The most Nelder-Mead iterations.
        margin: The fraction of each joint's range kept clear at both ends.
        max_velocity: The largest joint speed [rad/s], or ``None`` (no bound).

    Returns:
        ``(reference, condition)``.
    """
    from scipy.optimize import minimize

    model = robot.model
    base = BaseParameters.of(model)
    lo, hi = robot.lower.copy(), robot.upper.copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -math.pi / 2, math.pi / 2
    pad = margin * (hi - lo)
    lo, hi = lo + pad, hi - pad
    mid = 0.5 * (lo + hi)
    n = robot.nv
    t = np.linspace(0.0, period, samples, endpoint=False)
    rng = np.random.default_rng(seed)
    w = 2 * math.pi / period
    # x is (a, b) x joints x harmonics, flattened: each joint's coefficients scale with its range
    x0 = rng.normal(0.0, 0.25 * w, 2 * n * harmonics) * np.tile(np.repeat(0.5 * (hi - lo), harmonics), 2)

    def unpack(x: np.ndarray) -> Fourier:
        ab = x.reshape(2, n, harmonics)
        return Fourier(ab[0], ab[1], period, mid)

    def cost(x: np.ndarray) -> float:
        ref = unpack(x)
        q, v, a = ref(t)
        over = np.maximum(q - hi, 0) + np.maximum(lo - q, 0)
        penalty = 1e4 * float(np.sum(over**2))
        if max_velocity is not None:
            penalty += 1e4 * float(np.sum(np.maximum(np.abs(v) - max_velocity, 0) ** 2))
        c = np.linalg.cond(stacked_regressor(model, q, v, a, base.index))
        return (math.log10(c) if np.isfinite(c) else 20.0) + penalty

    res = minimize(cost, x0, method="Nelder-Mead", options={"maxiter": iterations, "xatol": 1e-6, "fatol": 1e-6})
    ref = unpack(res.x)
    q = ref(t)[0]
    if np.any(q > hi + 1e-9) or np.any(q < lo - 1e-9):  # the penalty is soft: scale into the limits
        span = np.maximum(np.abs(q - mid).max(axis=0), 1e-12)
        shrink = np.minimum(1.0, 0.5 * (hi - lo) / span)
        ref = Fourier(ref.a * shrink[:, None], ref.b * shrink[:, None], period, mid)
    return ref, float(np.linalg.cond(stacked_regressor(model, *ref(t), base.index)))


def noise_curve(result: SimulationResult, levels: np.ndarray, seed: int = 0, frame: str | None = None,
                start: float | None = None, stop: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Identification's error as measurement noise grows: ``(levels, relative error)``.

    At each level, white Gaussian noise of that fraction of each signal's RMS is added to the measured
    ``q``, ``v``, ``a`` and torque (one seeded draw per level), and the relative error of the base
    parameters against the truth, ``||estimate - truth|| / ||truth||``, is recorded. Level 0 is the
    noise-free run.

    Args:
        result: The run, with its robot and its accelerations.
        levels: The noise levels, fractions of each signal's RMS.
        seed: The seed of the noise.
        frame: Identify only the payload this frame holds (``None``: the whole robot).
        start: The start of the window [s] (default as :func:`identify_result`).
        stop: The end of the window [s].

    Raises:
        IdentificationError: the run's truth is unknown, or what :func:`identify_result` refuses.
    """
    base = identify_result(result, frame=frame, start=start, stop=stop)
    robot = _run_robot(result)
    if base.truth is None:
        raise IdentificationError("the run's truth is unknown here (a payload not on this frame): no curve")
    rng = np.random.default_rng(seed)
    errors = []
    for level in np.asarray(levels, float):
        noisy = {}
        for name in ("q", "v", "a", "tau"):
            x = getattr(result, name)
            rms = np.sqrt(np.mean(x**2, axis=0))
            noisy[name] = x + level * rms * rng.standard_normal(x.shape)
        ident = identify(robot, result.t, noisy["q"], noisy["v"], noisy["a"],

                         noisy["tau"] + result.disturbance, frame=frame, start=base.start, stop=base.stop,
                         max_condition=math.inf)
        errors.append(float(np.linalg.norm(ident.estimate - base.truth) / np.linalg.norm(base.truth)))
    return np.asarray(levels, float), np.asarray(errors)
