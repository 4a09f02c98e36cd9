"""Rigid-body algorithms over expressions: RNEA, CRBA, ABA and frame kinematics.

Written once over :mod:`lapgrasp.codegen.expr` expressions, the algorithms
are unrolled at generation time: each loop over joints runs in Python and
leaves straight-line expressions behind. They follow Pinocchio's
formulations in Featherstone's form, in each joint's local frame:

* spatial vectors are (linear, angular); ``X = liMi`` is the placement of
  joint ``i`` in its parent, ``X.actInv`` brings a motion from the parent's
  frame to ``i``'s, ``X.act`` a force from ``i``'s frame to the parent's;
* RNEA: ``v_i = X.actInv(v_parent) + S qd``, ``a_i = X.actInv(a_parent) + S qdd
  + v_i x S qd`` from ``a_0 = -gravity``; ``f_i = I_i a_i + v_i x* I_i v_i``;
  ``tau_i = S^T f_i``, ``f_parent += X.act(f_i)``; then ``tau += armature * a``,
  as Pinocchio's ``rnea`` does;
* CRBA: composite inertias, with ``armature`` added on the diagonal, as
  Pinocchio's ``crba`` does: ``rnea(q, v, a) = M(q) a + nle(q, v)`` holds with
  the armature inside ``M``;
* ABA: articulated inertias ``IA_parent += X.act(IA_i - U D^-1 U^T)`` with
  ``D = S^T IA S + armature``.

The inertial parameters are an argument ``theta`` of every dynamics
algorithm (:func:`lapgrasp.codegen.tree.inertial_parameters`: 10 per body,
then the armature), a sequence of expressions: the variables of the
generated functions, or numbers. The tree supplies only the geometry.

Mimic joints enter through the extended coordinates: ``v_ext = G v`` with one
coefficient (the mimic's scaling) per joint, and ``tau = G^T tau_ext``,
``M = G^T M_ext G``.
"""

from __future__ import annotations

from collections.abc import Sequence

from . import expr as E
from .tree import Frame, Joint, Tree, Vec3

Ex = E.Expr
# Fixed-length tuples, 3 and 3 x 3. A tuple built by a generator (tuple(... for j in range(3))) is
# tuple[Ex, ...] to mypy, so the helpers that build one say `type: ignore[return-value]`: the length is 3 by
# construction.
V3 = tuple[Ex, Ex, Ex]
M3 = tuple[V3, V3, V3]
Motion = tuple[V3, V3]  # (linear, angular)
Force = tuple[V3, V3]
#: ``liMi`` (or ``oMi``) by joint id: the rotation and translation of each joint's frame.
Placements = dict[int, tuple[M3, V3]]

ZERO3: V3 = (0.0, 0.0, 0.0)
ZERO6: Motion = (ZERO3, ZERO3)
IDENTITY: M3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

# -- 3-vectors and matrices -----------------------------------------------------


def vadd(a: V3, b: V3) -> V3:
    """``a + b``.

    Args:
        a: A 3-vector.
        b: Another.
    """
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def vsub(a: V3, b: V3) -> V3:
    """``a - b``.

    Args:
        a: A 3-vector.
        b: The 3-vector subtracted.
    """
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def vscale(a: V3, s: Ex) -> V3:
    """``a s``.

    Args:
        a: A 3-vector.
        s: A scalar.
    """
    return (E.mul(a[0], s), E.mul(a[1], s), E.mul(a[2], s))


def vneg(a: V3) -> V3:
    """``-a``.

    Args:
        a: A 3-vector.
    """
    return (E.neg(a[0]), E.neg(a[1]), E.neg(a[2]))


def vdot(a: V3, b: V3) -> Ex:
    """``a . b``.

    Args:
        a: A 3-vector.
        b: Another.
    """
    return E.dot(a, b)


def cross(a: V3, b: V3) -> V3:
    """``a x b``.

    Args:
        a: A 3-vector.
        b: Another.
    """
    return (
        E.sub(E.mul(a[1], b[2]), E.mul(a[2], b[1])),
        E.sub(E.mul(a[2], b[0]), E.mul(a[0], b[2])),
        E.sub(E.mul(a[0], b[1]), E.mul(a[1], b[0])),
    )


def matvec(R: M3, x: V3) -> V3:
    """``R x``.

    Args:
        R: A 3 x 3 matrix, by rows.
        x: A 3-vector.
    """
    return (E.dot(R[0], x), E.dot(R[1], x), E.dot(R[2], x))


def matTvec(R: M3, x: V3) -> V3:
    """``R^T x``.

    Args:
        R: A 3 x 3 matrix, by rows.
        x: A 3-vector.
    """
    return tuple(E.dot((R[0][j], R[1][j], R[2][j]), x) for j in range(3))  # type: ignore[return-value]


def matmul(A: M3, B: M3) -> M3:
    """``A B``.

    Args:
        A: A 3 x 3 matrix, by rows.
        B: Another.
    """
    cols = [(B[0][j], B[1][j], B[2][j]) for j in range(3)]
    return tuple(tuple(E.dot(A[i], cols[j]) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def matmul_t(A: M3, B: M3) -> M3:
    """``A B^T``.

    Args:
        A: A 3 x 3 matrix, by rows.
        B: Another.
    """
    return tuple(tuple(E.dot(A[i], B[j]) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def transpose(A: M3) -> M3:
    """``A^T``.

    Args:
        A: A 3 x 3 matrix, by rows.
    """
    return tuple(tuple(A[j][i] for j in range(3)) for i in range(3))  # type: ignore[return-value]


def madd(A: M3, B: M3) -> M3:
    """``A + B``.

    Args:
        A: A 3 x 3 matrix, by rows.
        B: Another.
    """
    return tuple(tuple(E.add(A[i][j], B[i][j]) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def msub(A: M3, B: M3) -> M3:
    """``A - B``.

    Args:
        A: A 3 x 3 matrix, by rows.
        B: The matrix subtracted.
    """
    return tuple(tuple(E.sub(A[i][j], B[i][j]) for j in range(3)) for i in range(3))  # type: ignore[return-value]


def skew(p: V3) -> M3:
    """``[p]x``, the matrix of ``x -> p x x``.

    Args:
        p: A 3-vector.
    """
    return ((0.0, E.neg(p[2]), p[1]), (p[2], 0.0, E.neg(p[0])), (E.neg(p[1]), p[0], 0.0))


def symmetric(A: Sequence[Sequence[Ex]]) -> M3:
    """``A``'s upper triangle mirrored: one node per pair of symmetric entries.

    Args:
        A: A 3 x 3 matrix, by rows; only its upper triangle is read.
    """
    return tuple(tuple(A[min(i, j)][max(i, j)] for j in range(3)) for i in range(3))  # type: ignore[return-value]


def sandwich(R: M3, A: M3, *, sym: bool) -> M3:
    """``R A R^T``; for a symmetric ``A`` only the upper triangle is computed.

    Args:
        R: A 3 x 3 matrix, by rows (a rotation).
        A: Another.
        sym: Whether ``A`` is symmetric.
    """
    X = matmul(R, A)
    if not sym:
        return matmul_t(X, R)
    return symmetric(tuple(tuple(E.dot(X[i], R[j]) if j >= i else 0.0 for j in range(3)) for i in range(3)))


# -- spatial algebra ------------------------------------------------------------------


def act_inv_motion(R: M3, p: V3, m: Motion) -> Motion:
    """A motion at the parent's frame expressed in the child's, ``(R, p)`` the child's placement.

    Args:
        R: The rotation of the child's frame in the parent's.
        p: The origin of the child's frame in the parent's.
        m: The motion (linear, angular), in the parent's frame.
    """
    lin, ang = m
    return matTvec(R, vsub(lin, cross(p, ang))), matTvec(R, ang)


def act_force(R: M3, p: V3, f: Force) -> Force:
    """A force in the child's frame expressed in the parent's.

    Args:
        R: The rotation of the child's frame in the parent's.
        p: The origin of the child's frame in the parent's.
        f: The force (linear, angular), in the child's frame.
    """
    lin = matvec(R, f[0])
    return lin, vadd(matvec(R, f[1]), cross(p, lin))


def motion_cross(v: Motion, m: Motion) -> Motion:
    """``v x m``.

    Args:
        v: A motion (linear, angular).
        m: Another.
    """
    return vadd(cross(v[1], m[0]), cross(v[0], m[1])), cross(v[1], m[1])


def force_cross(v: Motion, f: Force) -> Force:
    """``v x* f``.

    Args:
        v: A motion (linear, angular).
        f: A force (linear, angular).
    """
    return cross(v[1], f[0]), vadd(cross(v[1], f[1]), cross(v[0], f[0]))


def madd6(a: Motion, b: Motion) -> Motion:
    """``a + b`` of spatial vectors.

    Args:
        a: A spatial vector (linear, angular).
        b: Another.
    """
    return vadd(a[0], b[0]), vadd(a[1], b[1])


def mscale6(a: Motion, s: Ex) -> Motion:
    """``a s`` of a spatial vector.

    Args:
        a: A spatial vector (linear, angular).
        s: A scalar.
    """
    return vscale(a[0], s), vscale(a[1], s)


def sdot(s: Motion, f: Force) -> Ex:
    """``S^T f``.

    Args:
        s: A motion (linear, angular), a joint's subspace ``S``.
        f: A force (linear, angular).
    """
    return E.add(vdot(s[0], f[0]), vdot(s[1], f[1]))


class RigidInertia:
    """``(m, h = m c, I_o)``: a body's inertia about its frame's origin.

    Attributes:
        m: The mass.
        h: The first moment ``m c``, ``c`` the centre of mass.
        io: The rotational inertia about the frame's origin.
    """

    def __init__(self, m: Ex, h: V3, io: M3) -> None:
        self.m, self.h, self.io = m, h, io

    @classmethod
    def of(cls, tree: Tree, theta: Sequence[Ex], j: Joint) -> RigidInertia:
        """Joint ``j``'s body from its 10 parameters in ``theta`` (Pinocchio's dynamic parameters).

        Args:
            tree: The model's geometry.
            theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
            j: The joint carrying the body.
        """
        m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = theta[tree.body_parameters(j)]
        return cls(m, (hx, hy, hz), ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz)))

    def times(self, v: Motion) -> Force:
        """``I v``: the body's momentum at velocity ``v`` (or the force that gives it acceleration ``v``).

        Args:
            v: A motion (linear, angular), in the body's frame.
        """
        lin, ang = v
        return vsub(vscale(lin, self.m), cross(self.h, ang)), vadd(matvec(self.io, ang), cross(self.h, lin))

    def to_parent(self, R: M3, p: V3) -> RigidInertia:
        """This inertia, of a body whose frame is at ``(R, p)``, about the parent's origin and in its axes.

        Args:
            R: The rotation of the body's frame in the parent's.
            p: The origin of the body's frame in the parent's.
        """
        rh = matvec(R, self.h)
        h = vadd(rh, vscale(p, self.m))
        P, RH = skew(p), skew(rh)
        Z = matmul(P, RH)  # I' = R I R^T - [p][Rh] - [Rh][p] - m [p][p]
        PP = matmul(P, P)
        rir = sandwich(R, self.io, sym=True)
        io = symmetric(tuple(tuple(
            E.sub(E.sub(rir[i][j], E.add(Z[i][j], Z[j][i])), E.mul(self.m, PP[i][j])) if j >= i else 0.0
            for j in range(3)) for i in range(3)))
        return RigidInertia(self.m, h, io)

    def __add__(self, other: RigidInertia) -> RigidInertia:
        return RigidInertia(E.add(self.m, other.m), vadd(self.h, other.h), symmetric(madd(self.io, other.io)))


class ArticulatedInertia:
    """A symmetric 6x6 inertia in blocks: ``f = A lin + B ang``, ``n = B^T lin + C ang``.

    Attributes:
        A: The linear block (symmetric).
        B: The coupling block.
        C: The angular block (symmetric).
    """

    def __init__(self, A: M3, B: M3, C: M3) -> None:
        self.A, self.B, self.C = A, B, C

    @classmethod
    def of(cls, r: RigidInertia) -> ArticulatedInertia:
        """The rigid inertia ``r`` as a 6 x 6 one.

        Args:
            r: A body's inertia.
        """
        m = r.m
        return cls(((m, 0.0, 0.0), (0.0, m, 0.0), (0.0, 0.0, m)), vskew_neg(r.h), r.io)

    def times(self, v: Motion) -> Force:
        """``IA v``.

        Args:
            v: A motion (linear, angular).
        """
        lin, ang = v
        return vadd(matvec(self.A, lin), matvec(self.B, ang)), vadd(matTvec(self.B, lin), matvec(self.C, ang))

    def minus_outer(self, u: Force, ud: Force) -> ArticulatedInertia:
        """``IA - ud u^T`` for ``ud = u D^-1`` (symmetric).

        Args:
            u: The force ``U = IA S``.
            ud: ``U D^-1``.
        """
        ul, ua = u
        dl, da = ud
        A = symmetric(tuple(tuple(E.sub(self.A[i][j], E.mul(dl[i], ul[j])) if j >= i else 0.0 for j in range(3))
                            for i in range(3)))
        B = tuple(tuple(E.sub(self.B[i][j], E.mul(dl[i], ua[j])) for j in range(3)) for i in range(3))
        C = symmetric(tuple(tuple(E.sub(self.C[i][j], E.mul(da[i], ua[j])) if j >= i else 0.0 for j in range(3))
                            for i in range(3)))
        return ArticulatedInertia(A, B, C)  # type: ignore[arg-type]

    def to_parent(self, R: M3, p: V3) -> ArticulatedInertia:
        """``X^T IA X`` for ``X`` the motion transform from the parent's frame to the child's.

        Args:
            R: The rotation of the child's frame in the parent's.
            p: The origin of the child's frame in the parent's.
        """
        A = sandwich(R, self.A, sym=True)
        B = sandwich(R, self.B, sym=False)
        C = sandwich(R, self.C, sym=True)
        P = skew(p)
        Y = matmul(A, P)
        Z = matmul(P, B)
        PY = matmul(P, Y)
        B2 = msub(B, Y)
        C2 = symmetric(tuple(tuple(E.sub(E.add(C[i][j], E.add(Z[i][j], Z[j][i])), PY[i][j]) if j >= i else 0.0
                                   for j in range(3)) for i in range(3)))
        return ArticulatedInertia(A, B2, C2)

    def __add__(self, o: ArticulatedInertia) -> ArticulatedInertia:
        return ArticulatedInertia(symmetric(madd(self.A, o.A)), madd(self.B, o.B), symmetric(madd(self.C, o.C)))


def vskew_neg(h: V3) -> M3:
    """``-[h]x``.

    Args:
        h: A 3-vector.
    """
    return skew(vneg(h))


# -- joints ---------------------------------------------------------------------------


def _rotation(axis: Vec3, c: Ex, s: Ex) -> M3:
    """The rotation by the angle of cosine ``c`` and sine ``s`` about a unit ``axis``."""
    nonzero = [k for k in range(3) if axis[k] != 0.0]
    if len(nonzero) == 1 and abs(axis[nonzero[0]]) == 1.0:  # about +-x, +-y, +-z: no rounding of 1 - c
        k = nonzero[0]
        sk = s if axis[k] > 0 else E.neg(s)
        i, j = (k + 1) % 3, (k + 2) % 3
        R: list[list[Ex]] = [[0.0] * 3 for _ in range(3)]
        R[k][k] = 1.0
        R[i][i], R[j][j] = c, c
        R[i][j], R[j][i] = E.neg(sk), sk
        return tuple(tuple(r) for r in R)  # type: ignore[return-value]
    # Pinocchio's toRotationMatrix (Rodrigues): R = c I + s [a]x + (1 - c) a a^T
    x, y, z = axis
    t = E.sub(1.0, c)
    tx, ty, tz = E.mul(t, x), E.mul(t, y), E.mul(t, z)
    sx, sy, sz = E.mul(s, x), E.mul(s, y), E.mul(s, z)
    txy, txz, tyz = E.mul(tx, y), E.mul(tx, z), E.mul(ty, z)
    return (
        (E.add(E.mul(tx, x), c), E.sub(txy, sz), E.add(txz, sy)),
        (E.add(txy, sz), E.add(E.mul(ty, y), c), E.sub(tyz, sx)),
        (E.sub(txz, sy), E.add(tyz, sx), E.add(E.mul(tz, z), c)),
    )


def joint_coordinate(j: Joint, x: Sequence[Ex]) -> Ex:
    """The joint's rate from a tangent vector ``x`` (``v`` or ``a``): ``scaling * x[dof]``.

    Args:
        j: The joint.
        x: A tangent vector of the model (nv).
    """
    return E.mul(x[j.dof], j.scaling)


def joint_motion(j: Joint, q: Sequence[Ex]) -> tuple[M3, V3]:
    """The joint's own transform ``(R_J(q), p_J(q))``.

    Args:
        j: The joint.
        q: The configuration (nq).
    """
    if j.unbounded:
        return _rotation(j.axis, q[j.idx_q], q[j.idx_q + 1]), ZERO3
    theta = E.add(E.mul(q[j.idx_q], j.scaling), j.offset)
    if j.revolute:
        return _rotation(j.axis, E.cos(theta), E.sin(theta)), ZERO3
    return IDENTITY, vscale(j.axis, theta)


def placements(tree: Tree, q: Sequence[Ex]) -> Placements:
    """``liMi`` of every joint: its placement in the parent's frame times its motion.

    Args:
        tree: The model's geometry.
        q: The configuration (nq).
    """
    out = {}
    for j in tree.joints:
        Rj, pj = joint_motion(j, q)
        R0, p0 = j.rotation, j.translation
        out[j.id] = matmul(R0, Rj), vadd(p0, matvec(R0, pj))
    return out


def world_placements(tree: Tree, X: Placements, needed: set[int] | None = None) -> Placements:
    """``oMi`` of the joints in ``needed`` (and their ancestors), by ``oMi = oMparent liMi``.

    Args:
        tree: The model's geometry.
        X: ``liMi`` of every joint (:func:`placements`).
        needed: The joint ids wanted, their ancestors included; None for all.
    """
    out: Placements = {}
    for j in tree.joints:
        if needed is not None and j.id not in needed:
            continue
        R, p = X[j.id]
        if j.parent == 0:
            out[j.id] = R, p
        else:
            Rp, pp = out[j.parent]
            out[j.id] = matmul(Rp, R), vadd(pp, matvec(Rp, p))
    return out


def subspace(j: Joint) -> Motion:
    """The joint's motion subspace ``S`` (linear, angular), in its frame.

    Args:
        j: The joint.
    """
    return j.s_linear, j.s_angular


# -- algorithms -----------------------------------------------------------------------


def _forward_pass(tree: Tree, X: Placements, v: Sequence[Ex], a: Sequence[Ex],
                  a0: Motion) -> tuple[dict[int, Motion], dict[int, Motion]]:
    """Velocities and accelerations of every body, in its own frame."""
    vel: dict[int, Motion] = {}
    acc: dict[int, Motion] = {}
    for j in tree.joints:
        R, p = X[j.id]
        S = subspace(j)
        qd, qdd = joint_coordinate(j, v), joint_coordinate(j, a)
        vj = mscale6(S, qd)
        if j.parent == 0:
            vi = vj
            ai = act_inv_motion(R, p, a0)
        else:
            vi = madd6(act_inv_motion(R, p, vel[j.parent]), vj)
            ai = act_inv_motion(R, p, acc[j.parent])
        ai = madd6(ai, mscale6(S, qdd))
        ai = madd6(ai, motion_cross(vi, vj))
        vel[j.id], acc[j.id] = vi, ai
    return vel, acc


def _minus_gravity(tree: Tree) -> Motion:
    lin, ang = tree.gravity
    return vneg(lin), vneg(ang)


def _accumulate_up(tree: Tree, X: Placements, f: dict[int, Force]) -> dict[int, Force]:
    """``f_parent += X.act(f_i)`` from the leaves up; returns the totals."""
    f = dict(f)
    for j in reversed(tree.joints):
        if j.parent > 0:
            R, p = X[j.id]
            up = act_force(R, p, f[j.id])
            f[j.parent] = (vadd(f[j.parent][0], up[0]), vadd(f[j.parent][1], up[1]))
    return f


def _project(tree: Tree, per_joint: dict[int, Ex]) -> list[Ex]:
    """``G^T x_ext``: each joint's value times its scaling, summed per coordinate (in joint order)."""
    out: list[Ex] = [0.0] * tree.nv
    for j in tree.joints:
        out[j.dof] = E.add(out[j.dof], E.mul(per_joint[j.id], j.scaling))
    return out


def armature(tree: Tree, theta: Sequence[Ex], k: int) -> Ex:
    """The armature of velocity index ``k``.

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        k: The velocity index.
    """
    return theta[tree.armature_offset + k]


def rnea(tree: Tree, theta: Sequence[Ex], q: Sequence[Ex], v: Sequence[Ex], a: Sequence[Ex], *,
         gravity: bool = True) -> list[Ex]:
    """``tau = M(q) a + C(q, v) v + g(q)``, armature included (``+ armature * a``).

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        q: The configuration (nq).
        v: The velocity (nv).
        a: The acceleration (nv).
        gravity: Whether to include ``g(q)`` (without it, ``M(q) a + C(q, v) v``).
    """
    X = placements(tree, q)
    vel, acc = _forward_pass(tree, X, v, a, _minus_gravity(tree) if gravity else ZERO6)
    f = {}
    for j in tree.joints:
        I = RigidInertia.of(tree, theta, j)
        f[j.id] = madd6(I.times(acc[j.id]), force_cross(vel[j.id], I.times(vel[j.id])))
    f = _accumulate_up(tree, X, f)
    tau = _project(tree, {j.id: sdot(subspace(j), f[j.id]) for j in tree.joints})
    return [E.add(tau[k], E.mul(armature(tree, theta, k), a[k])) for k in range(tree.nv)]


def coriolis_transpose_times(tree: Tree, theta: Sequence[Ex], q: Sequence[Ex], v: Sequence[Ex]) -> list[Ex]:
    """``C(q, v)^T v = dT/dq`` (T the kinetic energy), for any C with ``dM/dt = C + C^T`` and ``C v = h - g``.

    With ``H_i`` the momentum of the subtree of joint ``i`` and ``v_i`` its
    body's velocity, ``dT/dq_i = -S_i^T (v_i x* H_i)``: one forward and one
    backward pass, as for RNEA.

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        q: The configuration (nq).
        v: The velocity (nv).
    """
    X = placements(tree, q)
    vel, _ = _forward_pass(tree, X, v, [0.0] * tree.nv, ZERO6)
    H = _accumulate_up(tree, X, {j.id: RigidInertia.of(tree, theta, j).times(vel[j.id]) for j in tree.joints})
    return _project(tree, {j.id: E.neg(sdot(subspace(j), force_cross(vel[j.id], H[j.id]))) for j in tree.joints})


def crba(tree: Tree, theta: Sequence[Ex], q: Sequence[Ex]) -> list[list[Ex]]:
    """The full symmetric ``M(q)``, armature on the diagonal.

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        q: The configuration (nq).
    """
    X = placements(tree, q)
    Ic = {j.id: RigidInertia.of(tree, theta, j) for j in tree.joints}
    ext: dict[tuple[int, int], Ex] = {}
    for j in reversed(tree.joints):
        F = Ic[j.id].times(subspace(j))
        ext[j.id, j.id] = sdot(subspace(j), F)
        up = j
        while up.parent > 0:
            R, p = X[up.id]
            F = act_force(R, p, F)
            up = tree.joint(up.parent)
            ext[up.id, j.id] = ext[j.id, up.id] = sdot(subspace(up), F)
        if j.parent > 0:
            R, p = X[j.id]
            Ic[j.parent] = Ic[j.parent] + Ic[j.id].to_parent(R, p)
    n = tree.nv
    M: list[list[Ex]] = [[0.0] * n for _ in range(n)]
    by_id = {j.id: j for j in tree.joints}
    for (i, k), value in ext.items():  # M = G^T M_ext G
        ji, jk = by_id[i], by_id[k]
        r, c = ji.dof, jk.dof
        if r <= c:
            M[r][c] = E.add(M[r][c], E.mul(value, E.mul(ji.scaling, jk.scaling)))
    for r in range(n):
        M[r][r] = E.add(M[r][r], armature(tree, theta, r))
        for c in range(r):
            M[r][c] = M[c][r]
    return M


def aba(tree: Tree, theta: Sequence[Ex], q: Sequence[Ex], v: Sequence[Ex], tau: Sequence[Ex]) -> list[Ex]:
    """Featherstone's articulated-body algorithm: ``a = M(q)^-1 (tau - h(q, v))``. No mimic joints.

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        q: The configuration (nq).
        v: The velocity (nv).
        tau: The generalized forces (nv).

    Raises:
        ValueError: ``tree`` has mimic joints.
    """
    if tree.has_mimic:
        raise ValueError("ABA does not apply to mimic joints; solve with the mass matrix")
    X = placements(tree, q)
    vel, _ = _forward_pass(tree, X, v, [0.0] * tree.nv, ZERO6)
    bias = {j.id: motion_cross(vel[j.id], mscale6(subspace(j), joint_coordinate(j, v))) for j in tree.joints}
    IA: dict[int, ArticulatedInertia] = {}
    pA: dict[int, Force] = {}
    for j in tree.joints:
        I = RigidInertia.of(tree, theta, j)
        IA[j.id] = ArticulatedInertia.of(I)
        pA[j.id] = force_cross(vel[j.id], I.times(vel[j.id]))
    U: dict[int, Force] = {}
    Dinv: dict[int, Ex] = {}
    u: dict[int, Ex] = {}
    for j in reversed(tree.joints):
        S = subspace(j)
        Uj = IA[j.id].times(S)
        D = E.add(sdot(S, Uj), armature(tree, theta, j.dof))
        Dinv[j.id] = E.div(1.0, D)
        u[j.id] = E.sub(tau[j.dof], sdot(S, pA[j.id]))
        U[j.id] = Uj
        if j.parent > 0:
            Ud = mscale6(Uj, Dinv[j.id])
            Ia = IA[j.id].minus_outer(Uj, Ud)
            pa = madd6(madd6(pA[j.id], Ia.times(bias[j.id])), mscale6(Ud, u[j.id]))
            R, p = X[j.id]
            IA[j.parent] = IA[j.parent] + Ia.to_parent(R, p)
            up = act_force(R, p, pa)
            pA[j.parent] = madd6(pA[j.parent], up)
    acc: dict[int, Motion] = {}
    qdd: list[Ex] = [0.0] * tree.nv
    a0 = _minus_gravity(tree)
    for j in tree.joints:
        R, p = X[j.id]
        ai = act_inv_motion(R, p, a0 if j.parent == 0 else acc[j.parent])
        ai = madd6(ai, bias[j.id])
        qdd_j = E.mul(Dinv[j.id], E.sub(u[j.id], sdot(ai, U[j.id])))
        qdd[j.dof] = qdd_j
        acc[j.id] = madd6(ai, mscale6(subspace(j), qdd_j))
    return qdd


def ldlt_solve(M: Sequence[Sequence[Ex]], b: Sequence[Ex]) -> list[Ex]:
    """``M^-1 b`` by ``M = L^T D L`` factored from the last row up (Featherstone's LTDL).

    Factored in that order, a kinematic tree's M has no fill-in: entries
    that are structurally zero (joints on different branches) stay zero and
    their terms are never generated.

    Args:
        M: A symmetric positive definite n x n matrix, by rows.
        b: The right-hand side (n).
    """
    n = len(b)
    H = [list(row) for row in M]
    dinv: list[Ex] = [0.0] * n
    for k in reversed(range(n)):
        dinv[k] = E.div(1.0, H[k][k])
        for i in reversed(range(k)):
            a = E.mul(H[k][i], dinv[k])
            for j in range(i + 1):
                H[i][j] = E.sub(H[i][j], E.mul(a, H[k][j]))
            H[k][i] = a
    x = list(b)
    for i in reversed(range(n)):  # L^T y = b
        for j in range(i):
            x[j] = E.sub(x[j], E.mul(H[i][j], x[i]))
    x = [E.mul(x[i], dinv[i]) for i in range(n)]
    for i in range(n):  # L x = z
        for j in range(i):
            x[i] = E.sub(x[i], E.mul(H[i][j], x[j]))
    return x


def forward_dynamics_ldlt(tree: Tree, theta: Sequence[Ex], q: Sequence[Ex], v: Sequence[Ex],
                          tau: Sequence[Ex]) -> list[Ex]:
    """``M(q)^-1 (tau - h(q, v))`` with the generated CRBA and RNEA.

    Args:
        tree: The model's geometry.
        theta: The inertial parameters (:func:`lapgrasp.codegen.tree.inertial_parameters`).
        q: The configuration (nq).
        v: The velocity (nv).
        tau: The generalized forces (nv).
    """
    M = crba(tree, theta, q)
    h = rnea(tree, theta, q, v, [0.0] * tree.nv)
    return ldlt_solve(M, [E.sub(tau[k], h[k]) for k in range(tree.nv)])


# -- frames ---------------------------------------------------------------------------


def _frame_world(tree: Tree, frame: Frame, q: Sequence[Ex]) -> tuple[Placements, list[Joint], Placements, M3, V3]:
    """``liMi``, the frame's chain of joints, their ``oMi``, and the frame's world rotation and position."""
    X = placements(tree, q)
    chain = tree.chain(frame.joint)
    O = world_placements(tree, X, {j.id for j in chain})
    if frame.joint == 0:
        return X, chain, O, IDENTITY, frame.translation
    R, p = O[frame.joint]
    return X, chain, O, R, vadd(p, matvec(R, frame.translation))


def frame_position(tree: Tree, frame: Frame, q: Sequence[Ex]) -> V3:
    """The frame's origin in the world.

    Args:
        tree: The model's geometry.
        frame: The frame.
        q: The configuration (nq).
    """
    return _frame_world(tree, frame, q)[4]


def frame_jacobian(tree: Tree, frame: Frame, q: Sequence[Ex]) -> list[list[Ex]]:
    """The 3 x nv translational rows of the frame's LOCAL_WORLD_ALIGNED Jacobian.

    Args:
        tree: The model's geometry.
        frame: The frame.
        q: The configuration (nq).
    """
    _, chain, O, _, pf = _frame_world(tree, frame, q)
    J: list[list[Ex]] = [[0.0] * tree.nv for _ in range(3)]
    for j in chain:
        R, o = O[j.id]
        col = matvec(R, j.s_linear)
        if j.revolute:
            col = vadd(col, cross(matvec(R, j.s_angular), vsub(pf, o)))
        for r in range(3):
            J[r][j.dof] = E.add(J[r][j.dof], E.mul(col[r], j.scaling))
    return J


def frame_classical_acceleration(tree: Tree, frame: Frame, q: Sequence[Ex], v: Sequence[Ex],
                                 a: Sequence[Ex]) -> V3:
    """The acceleration of the frame's origin in the world, ``J a + dJ/dt v`` (Pinocchio's "classical").

    Args:
        tree: The model's geometry.
        frame: The frame.
        q: The configuration (nq).
        v: The velocity (nv).
        a: The acceleration (nv).
    """
    if frame.joint == 0:
        return ZERO3
    X, _, O, _, _ = _frame_world(tree, frame, q)
    vel, acc = _forward_pass(tree, X, v, a, ZERO6)
    (vl, w), (al, alpha) = vel[frame.joint], acc[frame.joint]
    r = frame.translation
    v_point = vadd(vl, cross(w, r))
    local = vadd(vadd(al, cross(alpha, r)), cross(w, v_point))
    return matvec(O[frame.joint][0], local)


def frame_kinematics(tree: Tree, frame: Frame, q: Sequence[Ex],
                     v: Sequence[Ex]) -> tuple[V3, M3, list[list[Ex]], tuple[Ex, ...]]:
    """``(p, R, J, drift)`` of a frame, in Pinocchio's conventions.

    Its world position and rotation, its 6 x nv LOCAL_WORLD_ALIGNED Jacobian
    (linear rows, then angular) and its drift ``dJ/dt v`` (the classical
    acceleration of its origin and its angular acceleration at ``a = 0``).

    Args:
        tree: The model's geometry.
        frame: The frame.
        q: The configuration (nq).
        v: The velocity (nv).
    """
    zero = [0.0] * tree.nv
    J: list[list[Ex]] = [[0.0] * tree.nv for _ in range(6)]
    if frame.joint == 0:
        return frame.translation, frame.rotation, J, (0.0,) * 6
    X, chain, O, Rj, p = _frame_world(tree, frame, q)
    for j in chain:
        R, o = O[j.id]
        lin = matvec(R, j.s_linear)
        ang = matvec(R, j.s_angular)
        if j.revolute:
            lin = vadd(lin, cross(ang, vsub(p, o)))
        for row in range(3):
            J[row][j.dof] = E.add(J[row][j.dof], E.mul(lin[row], j.scaling))
            J[3 + row][j.dof] = E.add(J[3 + row][j.dof], E.mul(ang[row], j.scaling))
    vel, acc = _forward_pass(tree, X, v, zero, ZERO6)
    (vl, w), (al, alpha) = vel[frame.joint], acc[frame.joint]
    r = frame.translation
    v_point = vadd(vl, cross(w, r))
    linear = matvec(Rj, vadd(vadd(al, cross(alpha, r)), cross(w, v_point)))
    return p, matmul(Rj, frame.rotation), J, linear + matvec(Rj, alpha)
