"""Generated dynamics against Pinocchio, on random states: :func:`verify`."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..exceptions import CodegenMismatch
from .tree import Tree, inertial_parameters, read_tree

if TYPE_CHECKING:
    from .._typing import ArrayLike, FloatArray
    from .compiled import CompiledDynamics

    #: One comparison: the state, Pinocchio's result, the generated one, the tolerance and the floor of the
    #: denominator.
    _Row = tuple[dict[str, FloatArray], FloatArray, FloatArray, float, float]
    #: :meth:`_Comparisons.add` with its default tolerance and floor: ``add(name, state, expected, actual)``.
    _Add = Callable[[str, dict[str, FloatArray], ArrayLike, ArrayLike], None]

#: Relative agreement every generated function must reach.
TOLERANCE = 1e-13
#: Results are compared relative to ``max(|expected|, FLOOR * scale)``, ``scale`` the function's largest result
#: over the samples: a state where a result nearly vanishes is held to the rounding of its typical terms.
FLOOR = 1e-3
EPS = float(np.finfo(float).eps)


def random_state(model: pin.Model, tree: Tree, rng: np.random.Generator) -> FloatArray:
    """A configuration within the joint limits.

    A full turn where there are none; unit (cos, sin) for continuous joints.

    Args:
        model: The Pinocchio model.
        tree: Its geometry (:func:`lapgrasp.codegen.tree.read_tree`).
        rng: The random generator.
    """
    q: FloatArray = pin.neutral(model)
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    for j in tree.joints:
        if j.mimic:
            continue
        k = j.idx_q
        if j.unbounded:
            theta = rng.uniform(-np.pi, np.pi)
            q[k], q[k + 1] = np.cos(theta), np.sin(theta)
            continue
        default = np.pi if j.revolute else 1.0
        a = lo[k] if np.isfinite(lo[k]) and abs(lo[k]) < 1e6 else -default
        b = hi[k] if np.isfinite(hi[k]) and abs(hi[k]) < 1e6 else default
        q[k] = rng.uniform(a, b) if b > a else a
    return q


def base_at_origin(model: pin.Model) -> pin.Model:
    """``model`` with its root joints placed at the world's origin.

    The joint-space dynamics but gravity (M, C) do not depend on where the
    fixed base is. Pinocchio computes C in the world frame, where a body far
    from the origin brings terms m |p|^2 far larger than C: on the grasper's
    wrist, 46 cm down the shaft, its C^T v is right to 1e-11 only. At the
    origin it is right to 1e-15.

    Args:
        model: The Pinocchio model (not modified: a copy is returned).
    """
    m = model.copy()
    for j in range(1, m.njoints):
        if m.parents[j] == 0:
            m.jointPlacements[j] = pin.SE3.Identity()
    return m


@dataclass(frozen=True)
class Unmimicked:
    """A mimic model with its mimic joints freed: ``q_ext = expand_q(q)``, ``v_ext = G v``.

    Attributes:
        model: The freed Pinocchio model: each mimic joint a revolute or prismatic joint of its own.
        G: The constant map ``v_ext = G v``, shape ``(nv_ext, nv)``.
        tree: The :class:`~lapgrasp.codegen.tree.Tree` of the mimic model.
    """

    model: pin.Model
    G: FloatArray
    tree: Tree

    def expand_q(self, q: FloatArray) -> FloatArray:
        """The configuration ``q_ext`` of the freed model: each mimic joint's own coordinate from ``q``'s.

        Args:
            q: A configuration of the mimic model (nq).
        """
        out: list[ArrayLike] = []
        for j in self.tree.joints:
            if j.mimic:
                out.append([j.scaling * q[j.idx_q] + j.offset])
            else:
                out.append(q[j.idx_q:j.idx_q + (2 if j.unbounded else 1)])
        return np.concatenate(out)


def unmimicked(model: pin.Model) -> Unmimicked:
    """The same tree with every mimic joint a free joint of its own, for an independent C^T v.

    With the constraint ``v_ext = G v`` (constant G), ``M = G^T M_ext G`` and
    ``C = G^T C_ext G`` satisfies both ``dM/dt = C + C^T`` and ``C v = h - g``:
    ``C^T v = G^T C_ext^T v_ext``, from Pinocchio's C of a model without mimic joints.

    Args:
        model: A Pinocchio model with mimic joints.
    """
    tree = read_tree(model)
    ext = pin.Model()
    ext.name = model.name
    ext.gravity = model.gravity
    nv_ext = sum(1 for _ in tree.joints)
    G = np.zeros((nv_ext, model.nv))
    for k, j in enumerate(tree.joints):
        if j.mimic:
            axis = np.array(j.axis)
            jm = pin.JointModelRevoluteUnaligned(axis) if j.revolute else pin.JointModelPrismaticUnaligned(axis)
        else:
            jm = model.joints[j.id]
        jid = ext.addJoint(j.parent, jm, model.jointPlacements[j.id], j.name)
        ext.appendBodyToJoint(jid, model.inertias[j.id], pin.SE3.Identity())
        G[ext.joints[jid].idx_v, j.dof] = j.scaling
        assert ext.joints[jid].idx_v == k
    return Unmimicked(ext, G, tree)


def _symmetric(M: FloatArray) -> FloatArray:
    return np.triu(M) + np.triu(M, 1).T


class _Comparisons:
    """The comparisons :func:`verify` makes, by function, in the order they are first made."""

    def __init__(self, only: Collection[str] | None) -> None:
        self.only = only
        self.rows: dict[str, list[_Row]] = {}

    def want(self, fn: str) -> bool:
        """Whether to check the generated function ``fn`` (``rnea``, ``frame_jacobian``...)."""
        return self.only is None or fn in self.only

    def add(self, name: str, state: dict[str, FloatArray], expected: ArrayLike, actual: ArrayLike,
            tol: float | np.floating[Any] = TOLERANCE, floor: float | np.floating[Any] = 0.0) -> None:
        """Record a comparison of ``name``'s result ``actual`` with Pinocchio's ``expected`` at ``state``.

        Pinocchio (eigenpy) returns a one-column matrix as a vector: a 1-dof model's Jacobian is ``(3,)``
        or ``(6,)`` where the generated one is ``(3, 1)``. ``expected`` takes ``actual``'s shape when they
        hold as many numbers; any other difference of shape is a mismatch, never a broadcast.
        """
        e, a = np.asarray(expected, float).copy(), np.asarray(actual, float).copy()
        if e.shape != a.shape:
            if e.size != a.size:
                raise CodegenMismatch(f"{name} (shape {a.shape}, Pinocchio's {e.shape})", state, e, a,
                                      float("inf"), float(tol))
            e = e.reshape(a.shape)
        self.rows.setdefault(name, []).append((state, e, a, float(tol), float(floor)))

    def worst(self) -> dict[str, float]:
        """The largest relative error of each function; raises :class:`CodegenMismatch` at the first too large."""
        worst: dict[str, float] = {}
        for name, rows in self.rows.items():
            scale = max(float(np.linalg.norm(e)) for _, e, _, _, _ in rows)
            worst[name] = 0.0
            for state, expected, actual, tol, floor in rows:
                denom = max(float(np.linalg.norm(expected)), FLOOR * scale, floor, np.finfo(float).tiny)
                err = float(np.linalg.norm(actual - expected)) / denom
                if not err <= tol:  # also catches NaN
                    raise CodegenMismatch(name, state, expected, actual, err, tol)
                worst[name] = max(worst[name], err)
        return worst


def verify(model: pin.Model, compiled: CompiledDynamics, samples: int = 20, seed: int = 0,
           theta: FloatArray | None = None, only: Collection[str] | None = None) -> dict[str, float]:
    """Compare every compiled function (or those named in ``only``) with Pinocchio on ``samples`` random states.

    The compiled functions run on ``theta`` (default: ``model``'s own
    :func:`inertial_parameters`); Pinocchio on ``model``. Passing another
    model's ``theta`` checks that the two differ.

    Pinocchio's references: ``rnea``, ``crba`` (symmetrised),
    ``computeGeneralizedGravity``, ``nonLinearEffects``, ``aba`` (a Cholesky
    solve on mimic models, which ABA refuses), ``M v``, ``C^T v`` from
    ``computeCoriolisMatrix`` (on the base-at-origin model,
    :func:`base_at_origin`; on mimic models, where Pinocchio 4.1's C is wrong,
    that of the model without the mimic constraint, :func:`unmimicked`), and
    the frames' ``oMf``, ``getFrameJacobian`` and ``getFrameClassicalAcceleration``
    (LOCAL_WORLD_ALIGNED).

    Each must agree to :data:`TOLERANCE` relative to Pinocchio's result (with
    the floor :data:`FLOOR`; ``C^T v`` relative to ``|C| |v|``, see the
    comment there); forward dynamics to ``max(TOLERANCE, nv cond(M) eps)``,
    the accuracy any solve of ``M a = b`` has, times the cancellation
    ``(|tau| + |h|) / |tau - h|`` of forming ``b`` (at least 1), and by its residual
    ``|M a + h - tau| / (|M| |a| + |tau| + |h|)`` to :data:`TOLERANCE`. A
    Pinocchio result of as many numbers as the generated one but another
    shape (a one-column matrix returned as a vector) takes its shape.

    Args:
        model: The Pinocchio model the functions were compiled for (or one of the same geometry).
        compiled: The compiled dynamics (:func:`lapgrasp.codegen.compile_dynamics`).
        samples: The number of random states.
        seed: The seed of their random generator.
        theta: The inertial parameters the compiled functions run on; default ``model``'s own.
        only: The functions to check, by name: ``rnea``, ``frame_jacobian``, ``kinematics``...; default all.

    Returns:
        The largest relative error of each function over the samples.

    Raises:
        ValueError: ``theta`` of the wrong length.
        CodegenMismatch: the first disagreement, with the state and both results.
    """
    from ..model import forward_dynamics_function

    tree = read_tree(model, compiled.frame_ids)
    theta = inertial_parameters(model) if theta is None else np.ascontiguousarray(theta, dtype=float)
    if theta.shape != (tree.n_parameters,):
        raise ValueError(f"theta has shape {theta.shape}; this model has {tree.n_parameters} inertial parameters")
    data = model.createData()
    rng = np.random.default_rng(seed)
    nv = model.nv
    forward = forward_dynamics_function(model)
    if tree.has_mimic:
        um = unmimicked(model)
        cmodel = base_at_origin(um.model)
    else:
        um, cmodel = None, base_at_origin(model)
    cdata = cmodel.createData()
    cases = _Comparisons(only)
    for _ in range(samples):
        q = random_state(model, tree, rng)
        v, a = rng.normal(size=nv), rng.normal(size=nv)
        Mp, gp = _check_dynamics(model, data, compiled, theta, q, v, a, forward, cases)
        _check_coriolis(cmodel, cdata, um, compiled, theta, q, v, Mp, gp, cases)
        _check_frames(model, data, compiled, theta, q, v, a, cases)
        if compiled.kinematics is not None and cases.want("kinematics"):
            _check_kinematics(model, data, compiled, theta, q, v, cases.add)
    return cases.worst()


def _check_dynamics(model: pin.Model, data: pin.Data, compiled: CompiledDynamics, theta: FloatArray, q: FloatArray,
                    v: FloatArray, a: FloatArray, forward: Callable[..., Any],
                    cases: _Comparisons) -> tuple[FloatArray, FloatArray]:
    """``rnea``, ``crba``, ``gravity``, ``nle``, ``aba`` and ``mass_times`` at one state; Pinocchio's M and g."""
    nv = model.nv
    add, want = cases.add, cases.want
    out = np.empty(nv)
    if want("rnea"):
        compiled.rnea(theta, q, v, a, out)
        add("rnea", {"q": q, "v": v, "a": a}, pin.rnea(model, data, q, v, a), out)
    M = np.empty((nv, nv))
    Mp = _symmetric(pin.crba(model, data, q))
    if want("crba"):
        compiled.crba(theta, q, M)
        add("crba", {"q": q}, Mp, M)
    g = np.empty(nv)
    gp: FloatArray = pin.computeGeneralizedGravity(model, data, q).copy()
    if want("gravity"):
        compiled.gravity(theta, q, g)
        add("gravity", {"q": q}, gp, g)
    h = np.empty(nv)
    hp = pin.nonLinearEffects(model, data, q, v).copy()
    if want("nle"):
        compiled.nle(theta, q, v, h)
        add("nle", {"q": q, "v": v}, hp, h)
    if want("aba"):
        tau = pin.rnea(model, data, q, v, a).copy()
        acc = np.empty(nv)
        compiled.aba(theta, q, v, tau, acc)
        ap = np.asarray(forward(model, data, q, v, tau)).copy()
        b = tau - hp
        # a = M^-1 (tau - h): where tau and h nearly cancel (a 1-dof pendulum against gravity, cond(M) = 1),
        # the rounding of either, eps (|tau| + |h|), is amplified by (|tau| + |h|) / |tau - h| in a
        sizes = float(np.linalg.norm(tau) + np.linalg.norm(hp))
        cancel = max(1.0, sizes / max(float(np.linalg.norm(b)), float(np.finfo(float).tiny)))
        solve = max(TOLERANCE, nv * float(np.linalg.cond(Mp)) * EPS)
        add("aba", {"q": q, "v": v, "tau": tau}, ap, acc, solve * cancel)
        # backward error: |M a - b| against the terms |M| |a| + |tau| + |h| (b is their difference)
        terms = np.linalg.norm(Mp, 2) * np.linalg.norm(acc) + np.linalg.norm(tau) + np.linalg.norm(hp)
        add("aba (residual)", {"q": q, "v": v, "tau": tau}, b, Mp @ acc,
            TOLERANCE * terms / max(np.linalg.norm(b), np.finfo(float).tiny))
    mv = np.empty(nv)
    if want("mass_times"):
        compiled.mass_times(theta, q, v, mv)
        add("mass_times", {"q": q, "v": v}, Mp @ v, mv)
    return Mp, gp


def _check_coriolis(cmodel: pin.Model, cdata: pin.Data, um: Unmimicked | None, compiled: CompiledDynamics,
                    theta: FloatArray, q: FloatArray, v: FloatArray, Mp: FloatArray, gp: FloatArray,
                    cases: _Comparisons) -> None:
    """``coriolis_transpose_times`` and ``momentum_terms`` at one state, against ``cmodel``'s C.

    ``cmodel`` is the base-at-origin model, or that of the model without its mimic constraint ``um``.
    """
    nv = len(v)
    ctv = np.empty(nv)
    if um is None:
        C = pin.computeCoriolisMatrix(cmodel, cdata, q, v)
        ref, terms = C.T @ v, np.linalg.norm(C) * np.linalg.norm(v)
    else:
        v_ext = um.G @ v
        C = pin.computeCoriolisMatrix(cmodel, cdata, um.expand_q(q), v_ext)
        ref, terms = um.G.T @ (C.T @ v_ext), np.linalg.norm(C) * np.linalg.norm(v_ext)
    # relative to |C| |v|, the size of the products C^T v sums: they cancel, and Pinocchio's own C^T v is
    # right to 2e-14 of |C| |v| only (1e-12 of |C^T v| on the grasper's wrist)
    if cases.want("coriolis_transpose_times"):
        compiled.coriolis_transpose_times(theta, q, v, ctv)
        cases.add("coriolis_transpose_times", {"q": q, "v": v}, ref, ctv, floor=terms)
    if cases.want("momentum_terms"):
        p, c2, g2 = np.empty(nv), np.empty(nv), np.empty(nv)
        compiled.momentum_terms(theta, q, v, p, c2, g2)
        cases.add("momentum_terms", {"q": q, "v": v}, np.concatenate([Mp @ v, ref, gp]),
                  np.concatenate([p, c2, g2]), floor=terms)


def _check_frames(model: pin.Model, data: pin.Data, compiled: CompiledDynamics, theta: FloatArray, q: FloatArray,
                  v: FloatArray, a: FloatArray, cases: _Comparisons) -> None:
    """Each compiled frame's position, Jacobian and classical acceleration at one state."""
    nv = model.nv
    add, want = cases.add, cases.want
    if compiled.frames:
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
    for f in compiled.frames:
        if want("frame_position"):
            pos = np.empty(3)
            f.position(theta, q, pos)
            add(f"frame_position[{f.name}]", {"q": q}, data.oMf[f.id].translation, pos)
        if want("frame_jacobian"):
            J = np.empty((3, nv))
            f.jacobian(theta, q, J)
            Jp = pin.getFrameJacobian(model, data, f.id, pin.LOCAL_WORLD_ALIGNED)[:3]
            add(f"frame_jacobian[{f.name}]", {"q": q}, Jp, J)
        if want("frame_classical_acceleration"):
            ca = np.empty(3)
            f.classical_acceleration(theta, q, v, a, ca)
            cp = pin.getFrameClassicalAcceleration(model, data, f.id, pin.LOCAL_WORLD_ALIGNED).linear
            add(f"frame_classical_acceleration[{f.name}]", {"q": q, "v": v, "a": a}, cp, ca)


def _check_kinematics(model: pin.Model, data: pin.Data, compiled: CompiledDynamics, theta: FloatArray,
                      q: FloatArray, v: FloatArray, add: _Add) -> None:
    """The task kinematics against Pinocchio's ``oMf``, ``getFrameJacobian`` and accelerations at ``a = 0``.

    The accelerations are the classical and the angular one, all LOCAL_WORLD_ALIGNED.
    """
    from .source import kinematics_layout

    nv = model.nv
    ids = compiled.task_frame_ids
    K = np.zeros((len(ids), 6, nv + 5))
    assert compiled.kinematics is not None  # verify checks the kinematics of models with task frames only
    compiled.kinematics(theta, q, v, K)
    pin.forwardKinematics(model, data, q, v, np.zeros(nv))
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, q)
    lay = kinematics_layout(nv)
    for k, fid in enumerate(ids):
        name = model.frames[fid].name
        state = {"q": q, "v": v}
        add(f"kinematics[{name}].jacobian", state, pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED),
            K[k, :, :nv])
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        add(f"kinematics[{name}].drift", state, np.concatenate([acc.linear, acc.angular]), K[k, :, lay["drift"]])
        M = data.oMf[fid]
        add(f"kinematics[{name}].position", state, M.translation, K[k, :3, lay["position"]])
        add(f"kinematics[{name}].rotation", state, M.rotation, K[k, :3, lay["rotation"]:lay["rotation"] + 3])
