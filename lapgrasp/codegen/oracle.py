"""Generated dynamics against Pinocchio, on random states: :func:`verify`."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import CodegenMismatch
from .tree import Tree, inertial_parameters, read_tree

#: Relative agreement every generated function must reach.
TOLERANCE = 1e-13
#: Results are compared relative to ``max(|expected|, FLOOR * scale)``, ``scale`` the function's largest result
#: over the samples: a state where a result nearly vanishes is held to the rounding of its typical terms.
FLOOR = 1e-3
EPS = float(np.finfo(float).eps)


def random_state(model: pin.Model, tree: Tree, rng: np.random.Generator) -> np.ndarray:
    """A configuration within the joint limits (a full turn where there are none; unit (cos, sin) for
    continuous joints)."""
    q = pin.neutral(model)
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
    """
    m = model.copy()
    for j in range(1, m.njoints):
        if m.parents[j] == 0:
            m.jointPlacements[j] = pin.SE3.Identity()
    return m


@dataclass(frozen=True)
class Unmimicked:
    """A mimic model with its mimic joints freed: ``q_ext = expand_q(q)``, ``v_ext = G v``."""

    model: pin.Model
    G: np.ndarray
    tree: Tree

    def expand_q(self, q: np.ndarray) -> np.ndarray:
        out = []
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


def _symmetric(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def verify(model: pin.Model, compiled, samples: int = 20, seed: int = 0,
           theta: np.ndarray | None = None, only: Collection[str] | None = None) -> dict[str, float]:
    """Compare every compiled function (or those named in ``only``: ``rnea``, ``frame_jacobian``,
    ``kinematics``...) with Pinocchio on ``samples`` random states.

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
    the accuracy any solve of ``M a = b`` has, and by its residual
    ``|M a + h - tau| / (|M| |a| + |tau - h|)`` to :data:`TOLERANCE`.

    Returns:
        The largest relative error of each function over the samples.

    Raises:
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

    cases: dict[str, list] = {}  # name -> [(state, expected, actual, tolerance)]

    def want(fn: str) -> bool:
        return only is None or fn in only

    def add(name, state, expected, actual, tol=TOLERANCE, floor=0.0):
        cases.setdefault(name, []).append(
            (state, np.asarray(expected, float).copy(), np.asarray(actual, float).copy(), tol, floor))

    for _ in range(samples):
        q = random_state(model, tree, rng)
        v, a = rng.normal(size=nv), rng.normal(size=nv)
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
        gp = pin.computeGeneralizedGravity(model, data, q).copy()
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
            add("aba", {"q": q, "v": v, "tau": tau}, ap, acc, max(TOLERANCE, nv * np.linalg.cond(Mp) * EPS))
            b = tau - hp  # backward error: |M a - b| against the terms |M| |a| + |b|
            terms = np.linalg.norm(Mp, 2) * np.linalg.norm(acc) + np.linalg.norm(b)
            add("aba (residual)", {"q": q, "v": v, "tau": tau}, b, Mp @ acc,
                TOLERANCE * terms / max(np.linalg.norm(b), np.finfo(float).tiny))
        mv = np.empty(nv)
        if want("mass_times"):
            compiled.mass_times(theta, q, v, mv)
            add("mass_times", {"q": q, "v": v}, Mp @ v, mv)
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
        if want("coriolis_transpose_times"):
            compiled.coriolis_transpose_times(theta, q, v, ctv)
            add("coriolis_transpose_times", {"q": q, "v": v}, ref, ctv, floor=terms)
        if want("momentum_terms"):
            p, c2, g2 = np.empty(nv), np.empty(nv), np.empty(nv)
            compiled.momentum_terms(theta, q, v, p, c2, g2)
            add("momentum_terms", {"q": q, "v": v}, np.concatenate([Mp @ v, ref, gp]),
                np.concatenate([p, c2, g2]), floor=terms)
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
        if compiled.kinematics is not None and want("kinematics"):
            _check_kinematics(model, data, compiled, theta, q, v, add)

    worst: dict[str, float] = {}
    for name, rows in cases.items():
        scale = max(float(np.linalg.norm(e)) for _, e, _, _, _ in rows)
        worst[name] = 0.0
        for state, expected, actual, tol, floor in rows:
            denom = max(float(np.linalg.norm(expected)), FLOOR * scale, floor, np.finfo(float).tiny)
            err = float(np.linalg.norm(actual - expected)) / denom
            if not err <= tol:  # also catches NaN
                raise CodegenMismatch(name, state, expected, actual, err, tol)
            worst[name] = max(worst[name], err)
    return worst


def _check_kinematics(model: pin.Model, data: pin.Data, compiled, theta: np.ndarray, q: np.ndarray, v: np.ndarray,
                      add) -> None:
    """The task kinematics against Pinocchio's ``oMf``, ``getFrameJacobian`` and the classical and angular
    accelerations at ``a = 0`` (LOCAL_WORLD_ALIGNED)."""
    from .source import kinematics_layout

    nv = model.nv
    ids = compiled.task_frame_ids
    K = np.zeros((len(ids), 6, nv + 5))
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
