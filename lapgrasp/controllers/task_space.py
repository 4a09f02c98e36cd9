"""Resolved-acceleration computed torque in task space, with integral action and a remote centre of motion.

The paper's Section 4.1 tracks a task-space reference ``x = h(q)`` (its eq. 4)
by resolved acceleration control. Here the task is the tip position, with
optionally its orientation, stacked with the two lateral components of the
error of a remote centre of motion (RCM), the trocar that the instrument's
shaft must pass through:

- tip: ``e = x_d - x``, ``a_x = a_d + K_D e' + K_P e + K_I int(e)``, rows ``J_t a = a_x - J_t' v``;
- RCM: the point ``p_c`` of the instrument axis (from the ``shaft`` frame's origin ``p_s`` to the
  ``wrist_pitch`` joint's ``p_w``) nearest the trocar ``p_t``: ``u = (p_w - p_s) / L``,
  ``lambda = u . (p_t - p_s)``, ``p_c = p_s + lambda u``, ``J_c = J_s + (lambda / L) (J_w - J_s)``.
  The RCM error ``r = p_t - p_c`` is perpendicular to the axis, and ``r' = -P J_c v`` exactly
  (``P = I - u u^T``), and ``P r'' = -P (J_c a + J_c' v) - 2 lambda' u'`` exactly, with ``u' = (J_w - J_s) v / L``
  and ``lambda' = u' . r - u . J_s v`` the insertion rate. Two rows
  ``B^T J_c a = B^T (-k_D J_c v + k_P r + k_I P int(r) - J_c' v - 2 lambda' u')`` (``B`` two unit vectors
  perpendicular to ``u``; the solution does not depend on which) give
  ``P (r'' + k_D r' + k_P r + k_I int(r)) = 0``: the error equation, up to terms of order ``r u'``;
- orientation (optional): ``e_o = (R_x x R_dx + R_y x R_dy + R_z x R_dz) / 2`` against a constant
  ``R_d``, rows ``J_w a = K_P e_o - K_D w + K_I int(e_o) - J_w' v``;
- the stacked rows ``A a = b`` are solved by damped least squares with a null-space posture
  task ``a_0 = a_d + K_D (v_d - v) + K_P (q_d - q)`` (the joint reference and gains):
  ``a = a_0 + A^T (A A^T + mu^2 I)^-1 (b - A a_0)``, which is ``A^+ b + (I - A^+ A) a_0`` for ``mu = 0``;
- then ``u = rnea(q, v, a)``.

On an exact model where ``A`` is square and invertible (``mu = 0``), each task coordinate obeys
``e'' + K_D e' + K_P e + K_I int(e) = -(J M^-1 d)``: the joint-space error equation of
:mod:`lapgrasp.controllers.integral`, in task space.

The loop gives the law ``K``, the task kinematics of its three frames (tip, ``shaft``,
``wrist_pitch``: :func:`lapgrasp.codegen.source.kinematics_layout`), and ``tw``, the task work:
row 0 the task reference ``(x_d, v_d, a_d)`` at this instant, which the loop writes; rows
:data:`ROW_A` on the law's scratch. ``lp`` holds the task's gains and geometry (:data:`LP_SIZE` values:
``LP_*`` below); ``z`` the integrals of the tip, RCM and orientation errors (3 each, world frame).
The interface is that of :mod:`lapgrasp.controllers.pd`, plus :func:`output`, the measured task, which the
loop streams into its task metrics and records.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .. import schema
from .._io import show
from ..analysis import ErrorLoop
from ..exceptions import ControllerError, FrameNotFound, PlanError, ScenarioError, TrocarError
from ..loop.core import G_KD, G_KP, W_AD, W_AREF, W_QD, W_TAU, W_VD
from ..plan import TASK_KEYS, TaskPath, task_path
from ..references import Constant
from ..schema import Key, read_keys
from ..trocar import AXIS_FRAMES, joint_path, solve_ik
from .base import MODEL_KEYS, OPTION_KEYS, Controller, Gains, format_gains

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from .._typing import ArrayLike, FloatArray
    from ..model import Robot
    from ..references import Reference
    from .base import GainLike

NZ = 9
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = True

#: Task frames, in the order of ``K``: the tip, the shaft's origin, the wrist_pitch joint's origin.
FRAMES = ("tip", *AXIS_FRAMES)
#: The law's parameters ``lp``: tip gains K_P, K_D, K_I (3 each, per world axis), RCM gains, the RCM's
#: switch and trocar point [m], the orientation's switch, gains and target rotation (row by row), the
#: damping mu of the least-squares solve.
LP_KP, LP_KD, LP_KI = 0, 3, 6
LP_RCM_KP, LP_RCM_KD, LP_RCM_KI, LP_RCM_ON, LP_TROCAR = 9, 10, 11, 12, 13
LP_ORI_ON, LP_ORI_KP, LP_ORI_KD, LP_ORI_KI, LP_ORI_TARGET = 16, 17, 18, 19, 20
LP_DAMPING = 29
LP_SIZE = 30
#: Rows of ``tw`` (width ``max(n, 9)``): the reference, then the stacked Jacobian (up to 8 rows), its
#: Gram matrix, the right-hand side, the solution, the errors (tip, RCM, orientation) and a_0.
ROW_REF, ROW_A, ROW_G, ROW_B, ROW_Y, ROW_ERR, ROW_A0 = 0, 1, 9, 17, 18, 19, 20
ROWS = 21
#: The columns of K beyond the Jacobian's nv (codegen.source.kinematics_layout).
_DRIFT, _POS, _ROT = 0, 1, 2


def acceleration(  # noqa: C901 - a numba-compiled law, kept in one piece for speed
        q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, lp: FloatArray, K: FloatArray,
        tw: FloatArray) -> None:
    """The joint acceleration that resolves the stacked task [rad/s^2] (the module docstring).

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]), ``w[W_VD]`` (Reference velocity [rad/s]), ``w[W_AD]`` (Reference
            acceleration [rad/s^2]), ``w[W_AREF]`` (Written: the reference acceleration [rad/s^2]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KP]`` (The null-space posture's ``K_P`` per joint [1/s^2]), ``gains[G_KD]`` (The null-space
            posture's ``K_D`` per joint [1/s]).
        q: Position [rad].
        v: Velocity [rad/s].
        z: The integrals of the tip, RCM and orientation errors (3 each, world frame).
        lp: The task's gains and geometry (:data:`LP_SIZE` values, ``LP_*``).
        K: The task kinematics of :data:`FRAMES`.
        tw: The task work (:data:`ROWS` rows): row 0 the task reference, the others the law's scratch.
    """
    qd = w[W_QD]
    vd = w[W_VD]
    ad = w[W_AD]
    kp = gains[G_KP]
    kd = gains[G_KD]
    a_ref = w[W_AREF]
    n = q.shape[0]
    dr = n + _DRIFT
    ps = n + _POS
    rot = n + _ROT
    m = 0
    # the tip's position rows
    for r in range(3):
        x = K[0, r, ps]
        xdot = 0.0
        for j in range(n):
            xdot += K[0, r, j] * v[j]
        e = tw[ROW_REF, r] - x
        tw[ROW_ERR, r] = e
        ax = (tw[ROW_REF, 6 + r] + lp[LP_KD + r] * (tw[ROW_REF, 3 + r] - xdot) + lp[LP_KP + r] * e
              + lp[LP_KI + r] * z[r])
        for j in range(n):
            tw[ROW_A + m, j] = K[0, r, j]
        tw[ROW_B, m] = ax - K[0, r, dr]
        m += 1
    if lp[LP_RCM_ON] != 0.0:
        # the instrument axis, from the shaft's origin to the wrist's
        ux = K[2, 0, ps] - K[1, 0, ps]
        uy = K[2, 1, ps] - K[1, 1, ps]
        uz = K[2, 2, ps] - K[1, 2, ps]
        length = math.sqrt(ux * ux + uy * uy + uz * uz)
        ux /= length
        uy /= length
        uz /= length
        lam = (ux * (lp[LP_TROCAR] - K[1, 0, ps]) + uy * (lp[LP_TROCAR + 1] - K[1, 1, ps])
               + uz * (lp[LP_TROCAR + 2] - K[1, 2, ps]))
        w = lam / length
        # r = p_t - p_c; the axis' rate u' = (J_w - J_s) v / L and the insertion rate lambda' = u'.r - u.J_s v
        zu = ux * z[3] + uy * z[4] + uz * z[5]
        lam_dot = 0.0
        for r in range(3):
            pc = K[1, r, ps] + lam * (ux if r == 0 else (uy if r == 1 else uz))
            tw[ROW_ERR, 3 + r] = lp[LP_TROCAR + r] - pc
            udot = 0.0
            vs = 0.0
            for j in range(n):
                udot += (K[2, r, j] - K[1, r, j]) * v[j]
                vs += K[1, r, j] * v[j]
            tw[ROW_Y, r] = udot / length  # u', kept for the command below
            lam_dot += tw[ROW_Y, r] * tw[ROW_ERR, 3 + r] - (ux if r == 0 else (uy if r == 1 else uz)) * vs
        # the 3-vector of the command: P J_c a = -k_D P J_c v + k_P r + k_I P z - P J_c' v - 2 lambda' u'
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        for r in range(3):
            e = tw[ROW_ERR, 3 + r]
            vc = 0.0
            for j in range(n):
                vc += (K[1, r, j] + w * (K[2, r, j] - K[1, r, j])) * v[j]
            pz = z[3 + r] - zu * (ux if r == 0 else (uy if r == 1 else uz))
            c = (-lp[LP_RCM_KD] * vc + lp[LP_RCM_KP] * e + lp[LP_RCM_KI] * pz
                 - (K[1, r, dr] + w * (K[2, r, dr] - K[1, r, dr])) - 2.0 * lam_dot * tw[ROW_Y, r])
            if r == 0:
                c0 = c
            elif r == 1:
                c1 = c
            else:
                c2 = c
        # B: b1 = u x e_k / |.| for the world axis e_k least aligned with u, b2 = u x b1
        if abs(ux) <= abs(uy) and abs(ux) <= abs(uz):
            b1x, b1y, b1z = 0.0, uz, -uy  # u x e_x
        elif abs(uy) <= abs(uz):
            b1x, b1y, b1z = -uz, 0.0, ux  # u x e_y
        else:
            b1x, b1y, b1z = uy, -ux, 0.0  # u x e_z
        nb = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
        b1x /= nb
        b1y /= nb
        b1z /= nb
        b2x = uy * b1z - uz * b1y
        b2y = uz * b1x - ux * b1z
        b2z = ux * b1y - uy * b1x
        for s in range(2):
            bx = b1x if s == 0 else b2x
            by = b1y if s == 0 else b2y
            bz = b1z if s == 0 else b2z
            for j in range(n):
                tw[ROW_A + m, j] = (bx * (K[1, 0, j] + w * (K[2, 0, j] - K[1, 0, j]))
                                    + by * (K[1, 1, j] + w * (K[2, 1, j] - K[1, 1, j]))
                                    + bz * (K[1, 2, j] + w * (K[2, 2, j] - K[1, 2, j])))
            tw[ROW_B, m] = bx * c0 + by * c1 + bz * c2
            m += 1
    else:
        for r in range(3):
            tw[ROW_ERR, 3 + r] = 0.0
    if lp[LP_ORI_ON] != 0.0:
        for r in range(3):  # e_o = sum_c R[:, c] x R_d[:, c] / 2
            r1 = (r + 1) % 3
            r2 = (r + 2) % 3
            e = 0.0
            for c in range(3):
                e += 0.5 * (K[0, r1, rot + c] * lp[LP_ORI_TARGET + 3 * r2 + c]
                            - K[0, r2, rot + c] * lp[LP_ORI_TARGET + 3 * r1 + c])
            tw[ROW_ERR, 6 + r] = e
        for r in range(3):
            omega = 0.0
            for j in range(n):
                omega += K[0, 3 + r, j] * v[j]
                tw[ROW_A + m, j] = K[0, 3 + r, j]
            tw[ROW_B, m] = (lp[LP_ORI_KP] * tw[ROW_ERR, 6 + r] - lp[LP_ORI_KD] * omega + lp[LP_ORI_KI] * z[6 + r]
                            - K[0, 3 + r, dr])
            m += 1
    else:
        for r in range(3):
            tw[ROW_ERR, 6 + r] = 0.0
    # the posture a_0, and the right-hand side b - A a_0
    for j in range(n):
        tw[ROW_A0, j] = ad[j] + kd[j] * (vd[j] - v[j]) + kp[j] * (qd[j] - q[j])
    for i in range(m):
        x = tw[ROW_B, i]
        for j in range(n):
            x -= tw[ROW_A + i, j] * tw[ROW_A0, j]
        tw[ROW_Y, i] = x
    # G = A A^T + mu^2 I, factored in place as L L^T (Cholesky), then solved for y
    mu2 = lp[LP_DAMPING] * lp[LP_DAMPING]
    for i in range(m):
        for k in range(i + 1):
            x = mu2 if i == k else 0.0
            for j in range(n):
                x += tw[ROW_A + i, j] * tw[ROW_A + k, j]
            tw[ROW_G + i, k] = x
    for i in range(m):
        for k in range(i + 1):
            x = tw[ROW_G + i, k]
            for j in range(k):
                x -= tw[ROW_G + i, j] * tw[ROW_G + k, j]
            if i == k:
                tw[ROW_G + i, i] = math.sqrt(x)  # NaN if A loses rank at mu = 0: the loop then stops
            else:
                tw[ROW_G + i, k] = x / tw[ROW_G + k, k]
    for i in range(m):
        x = tw[ROW_Y, i]
        for j in range(i):
            x -= tw[ROW_G + i, j] * tw[ROW_Y, j]
        tw[ROW_Y, i] = x / tw[ROW_G + i, i]
    for i in range(m - 1, -1, -1):
        x = tw[ROW_Y, i]
        for j in range(i + 1, m):
            x -= tw[ROW_G + j, i] * tw[ROW_Y, j]
        tw[ROW_Y, i] = x / tw[ROW_G + i, i]
    for j in range(n):
        x = tw[ROW_A0, j]
        for i in range(m):
            x += tw[ROW_A + i, j] * tw[ROW_Y, i]
        a_ref[j] = x


def command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """RNEA's torque [N m].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_TAU]`` (``rnea(q, v, a_ref)`` [N m]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        u: Written: the command before saturation [N m].
    """
    tau = w[W_TAU]
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """The errors of the tip [m], the RCM [m] and the orientation [rad], as ``acceleration`` left them.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        tw: The task work (:data:`ROWS` rows): row 0 the task reference, the others the law's scratch.
        zdot: Written: the rate of ``z``.
    """
    for i in range(9):
        zdot[i] = tw[ROW_ERR, i]


def output(K: FloatArray, lp: FloatArray, y: FloatArray) -> None:
    """The measured task at the state ``K`` was computed at.

    ``y[0:3]`` the tip's position [m], ``y[3]`` the RCM error [m], the distance from the trocar to the
    instrument axis (``nan`` without an RCM).

    Args:
        K: The plant's task kinematics of :data:`FRAMES` at the sample.
        lp: The task's gains and geometry (:data:`LP_SIZE` values, ``LP_*``).
        y: Written: the tip's position ``y[0:3]`` [m] and the RCM error ``y[3]`` [m].
    """
    ps = K.shape[2] - 5 + _POS
    for r in range(3):
        y[r] = K[0, r, ps]
    if lp[LP_RCM_ON] == 0.0:
        y[3] = math.nan
        return
    # r = (p_t - p_s) - ((p_t - p_s) . u) u, u the unit axis from the shaft's origin to the wrist's
    lu = 0.0
    lt = 0.0
    for r in range(3):
        u = K[2, r, ps] - K[1, r, ps]
        lu += u * u
        lt += u * (lp[LP_TROCAR + r] - K[1, r, ps])
    lam = lt / lu
    d2 = 0.0
    for r in range(3):
        e = lp[LP_TROCAR + r] - K[1, r, ps] - lam * (K[2, r, ps] - K[1, r, ps])
        d2 += e * e
    y[3] = math.sqrt(d2)


class TaskSpaceComputedTorque(Controller):
    """Resolved-acceleration computed torque for the tip (:mod:`lapgrasp.controllers.task_space`).

    With integral action, an optional remote centre of motion and orientation, and a null-space posture.

    ``a_x = x_d'' + K_D (x_d' - x') + K_P (x_d - x) + K_I int(x_d - x)`` for the tip frame, stacked with the
    two lateral rows of the RCM error (its own PD+I) and, if asked, the orientation rows; solved for the
    joint acceleration by damped least squares, with a posture PD on the joint reference in the null
    space; then ``u = rnea(q, v, a)``.

    Args:
        robot: The controller's model, with the frames ``tip_frame`` and, for the RCM, ``shaft`` and
            ``wrist_pitch`` (the instrument axis runs from the first's origin to the second's).
        path: The task reference, a callable ``t -> (x_d, v_d, a_d)``, each ``(T, 3)`` [m, m/s, m/s^2]
            (:class:`lapgrasp.plan.TaskPath`).
        kp, kd, ki: The tip's gains [1/s^2, 1/s, 1/s^3], a scalar or one per world axis; ``ki = 0``: PD.
            Stable iff ``kp, kd > 0`` and ``kd kp > ki`` (Routh-Hurwitz, per axis).
        rcm: The trocar point [m] in the world, or ``None`` (no RCM rows).
        rcm_gains: ``(kp, kd, ki)`` of the RCM error; default the tip's (their first entries).
        orientation: A constant target rotation (3 x 3) of the tip frame in the world, or ``None``.
        orientation_gains: ``(kp, kd, ki)`` of the orientation error; default the tip's.
        posture_kp, posture_kd: The null-space posture gains on the joint reference [1/s^2, 1/s].
        damping: ``mu`` of the damped least squares, >= 0 (0: the exact pseudo-inverse, which fails at a
            singularity).
        tip_frame: The name of the tip's frame on ``robot``.
        saturate: As :class:`Controller`.
        allow_unstable: Warn instead of refusing gains that break Routh-Hurwitz (a study explores them).
    """

    TOML_TYPE = "task-space-computed-torque"
    EXAMPLE = ("panda-trocar-suture", {}, 0.25)
    SECTIONS = {"task": TASK_KEYS, "rcm": frozenset({"point"})}
    INITIAL_KEYS = frozenset({"solve_ik"})
    #: The RCM's gains vary per point as three numbers: ``rcm_gains_kp``, ``rcm_gains_kd``, ``rcm_gains_ki``.
    VECTORS = {"rcm_gains": ("kp", "kd", "ki")}
    KEYS = {
        "kp": Key("the tip's K_P, one number or one per world axis", "1/s^2", kind="xyz"),
        "kd": Key("the tip's K_D", "1/s", kind="xyz"),
        "ki": Key("the tip's K_I (0: PD)", "1/s^3", 0.0, "xyz"),
        "rcm_gains": Key("(kp, kd, ki) of the RCM error, or one number for all three; default the tip's",
                          "1/s^2, 1/s, 1/s^3", None, "vector"),
        "orientation": Key('"initial": hold the tip\'s initial orientation (none if absent)', "", None, "text"),
        "orientation_gains": Key("(kp, kd, ki) of the orientation error, or one number for all three; default the "
                                 "tip's", "1/s^2, 1/s, 1/s^3", None, "vector"),
        "posture_kp": Key("the null-space posture's K_P per joint", "1/s^2", 25.0),
        "posture_kd": Key("the null-space posture's K_D per joint", "1/s", 10.0),
        "damping": Key("mu of the damped least squares (0: the exact pseudo-inverse)", "", 1e-3, "number"),
        "saturate": OPTION_KEYS["saturate"],
    } | MODEL_KEYS
    name = "task-space computed torque (resolved acceleration)"
    integral = False

    @classmethod
    def from_table(cls, table: Mapping[str, Any], model: Robot, *, reference: Reference | None = None,
                   path: Callable[[FloatArray], tuple[ArrayLike, ArrayLike, ArrayLike]] | None = None,
                   rcm: ArrayLike | None = None, tip_frame: str = "tip",
                   q0: ArrayLike | None = None) -> TaskSpaceComputedTorque:
        """The task-space law of a scenario's ``[controller]``, on the path and trocar of its ``[task]``, ``[rcm]``.

        Args:
            table: The ``[controller]`` table.
            model: The model the law computes with.
            reference: Unused: the posture's reference is the loop's joint reference.
            path: The tip's path (``[task]``, :class:`lapgrasp.plan.TaskPath`).
            rcm: The trocar point [m] (``[rcm] point``), or ``None``.
            tip_frame: The tip's frame (``[robot] tip_frame``).
            q0: The initial configuration [rad], where ``orientation = "initial"`` reads the tip's rotation.

        Raises:
            ScenarioError: a bad key, or ``orientation`` other than ``"initial"``.
        """
        table = cls.refuse_foreign(table)
        if "orientation" in table and table["orientation"] != "initial":
            raise ScenarioError(f'[controller] orientation must be "initial" (hold the tip\'s initial orientation), '
                                f"got {show(table['orientation'])}")
        args = read_keys(cls.SECTION, cls.KEYS, table, model.nv)
        for key in MODEL_KEYS:
            args.pop(key)
        for key in ("rcm_gains", "orientation_gains"):  # one number stands for kp, kd and ki
            if key in table and not isinstance(table[key], list):
                args[key] = np.full(3, args[key][0])
        if path is None:
            raise ControllerError("a task-space law needs path, the tip's reference t -> (x_d, v_d, a_d)")
        orientation = args.pop("orientation")
        if orientation is not None:
            if q0 is None:
                raise ControllerError('orientation = "initial" needs q0, the configuration whose tip rotation to hold')
            data = model.model.createData()
            pin.framesForwardKinematics(model.model, data, np.asarray(q0, dtype=float))
            orientation = data.oMf[model.frame_id(tip_frame)].rotation.copy()
        return cls(model, path, rcm=rcm, tip_frame=tip_frame, orientation=orientation, **args)

    @classmethod
    def from_scenario(cls, spec: Mapping[str, Any], robot: Robot, model: Robot, reference: Reference | None,
                      duration: float, dt: float) -> tuple[Controller, Reference, FloatArray | None, dict[str, Any]]:
        """The law with its path (``[task]``), its trocar (``[rcm]``) and its initial configuration.

        ``[initial] q`` is the posture, or with ``solve_ik`` the inverse kinematics' guess. The path is checked
        against its depth range and the wall, and resolved into joint space on the plant's own model
        (:func:`lapgrasp.trocar.joint_path`), so that a path that leaves the joint limits or the reachable set
        through the trocar is refused here, with its time, before anything runs. The joint reference (the
        posture's) is ``[reference]``, or the initial configuration held; the run's info gets the wall's
        normal (``entry``), for the viewer.

        Args:
            spec: The whole scenario.
            robot: The plant.
            model: The model the law computes with.
            reference: ``[reference]``, read, or ``None``.
            duration: The run's length [s].
            dt: The plant step [s].

        Raises:
            ScenarioError: no ``[task]``, a bad key, a path or a start the checks refuse.
        """
        cs = spec["controller"]
        if "task" not in spec:
            raise ScenarioError(f"[controller] type {cls.TOML_TYPE!r} needs [task], the tip's path")
        trocar = None
        if "rcm" in spec:
            schema.check_keys("rcm", spec["rcm"], cls.SECTIONS["rcm"], {"point"})
            trocar = schema.vector("rcm.point", spec["rcm"]["point"], 3)
        try:
            path = task_path(spec["task"], trocar)
        except PlanError as e:
            raise ScenarioError(f"[task] {e}") from e
        tip = spec["robot"].get("tip_frame", "tip")
        q0 = _start(spec.get("initial", {}), robot, path, trocar, tip)
        controller = cls.from_table(cs, model, path=path, rcm=trocar, tip_frame=tip, q0=q0)
        # the resolution into joint space runs on the plant's own model
        exact = cls.from_table(cs, robot, path=path, rcm=trocar, tip_frame=tip, q0=q0) if model is not robot \
            else controller
        try:
            joint_path(exact, q0, duration, dt)
        except TrocarError as e:
            raise ScenarioError(f"[task] {e}") from e
        entry = schema.vector("task.entry", spec["task"]["entry"], 3)
        info = {"entry": (entry / np.linalg.norm(entry)).tolist()}  # the wall's normal, into the body
        return controller, reference if reference is not None else Constant(q0), q0, info

    def __init__(self, robot: Robot, path: Callable[[FloatArray], tuple[ArrayLike, ArrayLike, ArrayLike]],
                 kp: GainLike, kd: GainLike, ki: GainLike = 0.0,
                 rcm: ArrayLike | None = None, rcm_gains: ArrayLike | None = None,
                 orientation: ArrayLike | None = None, orientation_gains: ArrayLike | None = None,
                 posture_kp: GainLike = 25.0, posture_kd: GainLike = 10.0, damping: float = 1e-3,
                 tip_frame: str = "tip", *, saturate: bool = False, allow_unstable: bool = False) -> None:
        if not callable(path):
            raise ControllerError("path must be a callable t -> (x_d, v_d, a_d), such as lapgrasp.plan.TaskPath")
        self.path = path
        self.task_gains = Gains.of(3, kp, kd, ki)
        self.task_gains.validate(integral=bool(np.any(self.task_gains.ki)), allow_unstable=allow_unstable)
        frames = [tip_frame, FRAMES[1], FRAMES[2]]
        for name in frames[:1] + (frames[1:] if rcm is not None else []):
            if not robot.model.existFrame(name):
                raise FrameNotFound(name, [f.name for f in robot.model.frames])
        if rcm is None and not all(robot.model.existFrame(f) for f in frames[1:]):
            frames[1:] = [tip_frame, tip_frame]  # no instrument axis: its rows are off anyway
        self.task_frames = tuple(int(robot.model.getFrameId(f)) for f in frames)
        self.tip_frame = tip_frame
        self.rcm = None if rcm is None else _point("rcm", rcm)
        tip = self.task_gains
        self.rcm_gains = _triple("rcm_gains", rcm_gains, tip, allow_unstable=allow_unstable)
        self.orientation = None if orientation is None else _rotation("orientation", orientation)
        self.orientation_gains = _triple("orientation_gains", orientation_gains, tip, allow_unstable=allow_unstable)
        if not (np.isfinite(damping) and damping >= 0):
            raise ControllerError(f"damping must be >= 0 (the least squares' mu), got {damping}")
        self.damping = float(damping)
        super().__init__(robot, Gains.of(robot.nv, posture_kp, posture_kd), saturate=saturate)
        lp = np.zeros(LP_SIZE)
        lp[LP_KP:LP_KP + 3] = tip.kp
        lp[LP_KD:LP_KD + 3] = tip.kd
        lp[LP_KI:LP_KI + 3] = tip.ki
        lp[LP_RCM_KP:LP_RCM_KI + 1] = self.rcm_gains
        if self.rcm is not None:
            lp[LP_RCM_ON] = 1.0
            lp[LP_TROCAR:LP_TROCAR + 3] = self.rcm
        if self.orientation is not None:
            lp[LP_ORI_ON] = 1.0
            lp[LP_ORI_TARGET:LP_ORI_TARGET + 9] = self.orientation.ravel()
        lp[LP_ORI_KP:LP_ORI_KI + 1] = self.orientation_gains
        lp[LP_DAMPING] = self.damping
        self.law_parameters = lp

    def error_loops(self) -> list[ErrorLoop]:
        """The tip's three axes, the RCM's and the orientation's loops when they are on, and the posture's."""
        tip = [ErrorLoop.pid(f"the tip's {axis} axis", float(kp), float(kd), float(ki)) for axis, kp, kd, ki in
               zip("xyz", self.task_gains.kp, self.task_gains.kd, self.task_gains.ki, strict=True)]
        extra = [ErrorLoop.pid(what, float(g[0]), float(g[1]), float(g[2])) for what, g, on in
                 (("the RCM", self.rcm_gains, self.rcm is not None),
                  ("the orientation", self.orientation_gains, self.orientation is not None)) if on]
        posture = [ErrorLoop.pid(f"the posture of joint {name!r}", float(kp), float(kd)) for name, kp, kd in
                   zip(self.robot.joint_names, self.gains.kp, self.gains.kd, strict=True)]
        return tip + extra + posture

    def _state_size(self, robot: Robot) -> int:
        return NZ

    def point_values(self) -> dict[str, FloatArray]:
        """As the base class's, with the RCM's gains as they are (the tip's first entries by default)."""
        return super().point_values() | {"rcm_gains": self.rcm_gains.copy()}

    def task_reference(self, t: ArrayLike) -> FloatArray:
        """The task reference ``(x_d, v_d, a_d)`` at times ``t``, ``(T, 9)``, checked finite.

        Args:
            t: The times [s].
        """
        x, v, a = (np.atleast_2d(np.asarray(y, float)) for y in self.path(np.asarray(t, float)))
        out = np.hstack([x, v, a])
        if out.shape != (np.size(t), 9) or not np.all(np.isfinite(out)):
            raise ControllerError(f"the task path gave {out.shape} values (or non-finite ones) for {np.size(t)} "
                                  "times; it must give (x_d, v_d, a_d), each (T, 3), finite")
        return out

    def describe(self) -> str:
        """One line naming the controller, its gains and its tasks."""
        g = self.task_gains
        parts = [f"kp={format_gains(g.kp)}", f"kd={format_gains(g.kd)}"]
        if np.any(g.ki):
            parts.append(f"ki={format_gains(g.ki)}")
        if self.rcm is not None:
            parts.append("RCM at [" + ", ".join(f"{x:.4g}" for x in self.rcm) + "] m")
        if self.orientation is not None:
            parts.append("orientation")
        return f"{self.name} ({', '.join(parts)}, damping {self.damping:g})"



def _point(name: str, value: ArrayLike) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} must be a point [x, y, z] in metres, got {value!r}")
    return arr


def _triple(name: str, value: ArrayLike | None, default: Gains, *, allow_unstable: bool) -> FloatArray:
    """``(kp, kd, ki)`` of a sub-task, checked by Routh-Hurwitz; default the tip's first entries."""
    if value is None:
        return np.array([default.kp[0], default.kd[0], default.ki[0]])
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} must be (kp, kd, ki), three numbers, got {value!r}")
    Gains.of(1, *arr).validate(integral=bool(arr[2]), allow_unstable=allow_unstable)
    return arr


def _rotation(name: str, value: ArrayLike) -> FloatArray:
    R = np.asarray(value, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not np.linalg.det(R) > 0:
        raise ControllerError(f"{name} must be a rotation matrix (3 x 3, orthonormal, det +1)")
    return R


def _start(init: Mapping[str, Any], robot: Robot, path: TaskPath, trocar: FloatArray | None, tip: str) -> FloatArray:
    """A task-space run's initial configuration: ``[initial] q``, or with ``solve_ik`` the IK's from it."""
    given = init.get("q", "reference")
    q0 = None if given == "reference" else schema.vector("initial.q", given if isinstance(given, list)
                                                         else [given] * robot.nv, robot.nv)
    if schema.boolean("initial.solve_ik", init.get("solve_ik", False)):
        if q0 is None:
            raise ScenarioError("[initial] solve_ik = true needs q, the inverse kinematics' first guess [rad]")
        try:
            q0 = solve_ik(robot, path(0.0)[0], trocar, q0, tip_frame=tip).q
        except TrocarError as e:
            raise ScenarioError(f"[initial] solve_ik: {e}") from e
    if q0 is None:
        raise ScenarioError("[initial] q is needed for a task-space controller (the posture, or the inverse "
                            "kinematics' guess with solve_ik = true)")
    return q0
