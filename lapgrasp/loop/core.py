"""The closed loop, written once: a controller law, saturation, anti-windup and the plant, stepped in time.

This file is the loop's one definition. It is ordinary Python over numpy
arrays that numba's nopython mode also compiles, and it calls names that are
not defined here; each back-end binds them (:mod:`lapgrasp.loop`):

- the laws (:mod:`lapgrasp.controllers.pd` gives the interface), chosen at
  run time by their index ``law`` in :data:`lapgrasp.loop.LAWS`:
  ``law_acceleration(law, ...)``, ``law_command(law, ...)``,
  ``law_rate(law, ...)``, ``law_uses_mass(law)``, ``law_uses_momentum(law)``,
  ``law_uses_regressor(law)`` and ``law_uses_task(law)``;
- the controller's model: ``c_rnea(theta, q, v, a, tau)``, ``c_crba(theta, q, M)``,
  ``c_momentum(theta, q, v, p, ctv, g)`` (``p = M v``, ``ctv = C^T v``, ``g``) and, for a
  regressor law, ``c_regressor(basis, unit, q, v, v_r, a_r, inv_eps, work, Y)``, the base
  columns of ``Y(q, v, v_r, a_r)`` (:func:`regressor_by_columns` on the compiled back-end) and, for a
  task-space law, ``c_kinematics(theta, q, v, K)``, the kinematics of the task frames
  (:func:`lapgrasp.codegen.source.kinematics_layout`);
- the plant's model: ``p_aba(theta, q, v, tau, a)``, ``p_jacobian(theta, q, J)``,
  the translational rows of the tool frame's world-aligned Jacobian, and, for a task-space law,
  ``p_kinematics``, the plant's task kinematics, on which ``law_task_output(law, K, lp, y)`` measures
  the task (the tip and the RCM error) that the loop streams into its task metrics. The plant's
  ``theta`` switches to ``p_payload`` from sample ``k_payload`` on (a grasped payload).

``theta`` holds a model's inertial parameters and armature
(:func:`lapgrasp.codegen.inertial_parameters`): the compiled back-end takes them
at run time, so a scaled or mismatched model, or a study's model error per
point, runs on the same compiled code; the reference back-end runs a copy of
its ``pin.Model`` that carries the ``theta`` it is given (one per distinct vector).

The *reference* back-end binds Pinocchio's ``rnea``, ``crba``, ``aba``,
``computeCoriolisMatrix``, ``computeGeneralizedGravity`` and
``computeFrameJacobian`` and runs this file as Python: it is the executable
definition of the loop. The *compiled* back-end binds the straight-line
dynamics generated from the same Pinocchio models (:mod:`lapgrasp.codegen`)
and compiles this file with numba. One differential test holds them equal.

Options are runtime values (:class:`lapgrasp.loop.LoopOptions` declares and
validates them), so one compiled loop per law and model serves every option:
integrator, sampled or continuous control, saturation and anti-windup,
feed-forward of a measured disturbance, joint damping and friction, and a
disturbance that is a joint torque or a force at the tool frame.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    # lapgrasp.loop pastes this file's body into a generated module: the imports are absolute
    from lapgrasp._typing import FloatArray, IntArray

    # The names each back-end binds (lapgrasp.loop), declared for the type checker only: at run time
    # they stay undefined here, and nothing shadows the bindings.
    def law_acceleration(law: int, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, vd: FloatArray,
                         ad: FloatArray, kp: FloatArray, kd: FloatArray, ki: FloatArray, lp: FloatArray,
                         K: FloatArray, tw: FloatArray, a_ref: FloatArray, v_ref: FloatArray) -> None:
        """Law ``law``'s :func:`lapgrasp.controllers.pd.acceleration`."""

    def law_command(law: int, tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray,
                    v_ref: FloatArray, kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
        """Law ``law``'s :func:`lapgrasp.controllers.pd.command`."""

    def law_rate(law: int, u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray,
                 ki: FloatArray, ko: FloatArray, M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray,
                 Y: FloatArray, v_ref: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
        """Law ``law``'s :func:`lapgrasp.controllers.pd.rate`."""

    def law_task_output(law: int, K: FloatArray, lp: FloatArray, y: FloatArray) -> None:
        """Law ``law``'s :func:`lapgrasp.controllers.task_space.output` (a task-space law's)."""

    def law_uses_mass(law: int) -> bool:
        """Law ``law``'s ``USES_MASS``."""

    def law_uses_momentum(law: int) -> bool:
        """Law ``law``'s ``USES_MOMENTUM``."""

    def law_uses_regressor(law: int) -> bool:
        """Law ``law``'s ``USES_REGRESSOR``."""

    def law_uses_task(law: int) -> bool:
        """Law ``law``'s ``USES_TASK``."""

    def c_rnea(theta: FloatArray, q: FloatArray, v: FloatArray, a: FloatArray, tau: FloatArray) -> None:
        """The controller's ``tau = M(q) a + C(q, v) v + g(q)`` [N m]."""

    def c_crba(theta: FloatArray, q: FloatArray, M: FloatArray) -> None:
        """The controller's ``M(q)``, full."""

    def c_momentum(theta: FloatArray, q: FloatArray, v: FloatArray, p: FloatArray, ctv: FloatArray,
                   g: FloatArray) -> None:
        """The controller's ``p = M(q) v``, ``ctv = C(q, v)^T v`` and ``g(q)``."""

    def c_regressor(basis: IntArray, unit: FloatArray, q: FloatArray, v: FloatArray, vr: FloatArray,
                    ar: FloatArray, inv_eps: float, work: FloatArray, Y: FloatArray) -> None:
        """The controller's base regressor columns ``Y`` (:func:`regressor_by_columns`)."""

    def c_kinematics(theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray) -> None:
        """The controller's task kinematics (:func:`lapgrasp.codegen.source.kinematics_layout`)."""

    def p_aba(theta: FloatArray, q: FloatArray, v: FloatArray, tau: FloatArray, a: FloatArray) -> None:
        """The plant's forward dynamics ``a`` [rad/s^2] under ``tau``."""

    def p_jacobian(theta: FloatArray, q: FloatArray, J: FloatArray) -> None:
        """The translational rows of the tool frame's world-aligned Jacobian on the plant."""

    def p_kinematics(theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray) -> None:
        """The plant's task kinematics (:func:`lapgrasp.codegen.source.kinematics_layout`)."""

    def prange(stop: int) -> range:
        """Numba's parallel ``range`` (``range`` itself on the reference back-end)."""

EULER = 0
RK4 = 1
#: |q| + |v| summed over joints beyond which a run has diverged, whatever the arithmetic still returns
#: (a computed-torque law cancels its own huge terms, so an unstable loop need not overflow).
DIVERGED_STATE = 1e12
AW_NONE = 0
AW_CONDITIONAL = 1
AW_BACK_CALCULATION = 2


def control(law: int, c_theta: FloatArray, basis: IntArray, lp: FloatArray, q: FloatArray, v: FloatArray,
            z: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray, dm: FloatArray, kp: FloatArray,
            kd: FloatArray, ki: FloatArray, ko: FloatArray, kb: FloatArray, lim: FloatArray,
            saturate: bool, anti_windup: int, feedforward: bool,  # noqa: FBT001 - numba-compiled, called positionally
            inv_eps: float, scratch: FloatArray, work: FloatArray, M: FloatArray, Y: FloatArray, unit: FloatArray,
            K: FloatArray, tw: FloatArray, u: FloatArray, zdot: FloatArray) -> None:
    """The law at one state, on the controller's model ``c_theta``.

    Writes the applied command ``u`` and the rate ``zdot`` of ``z``.

    A regressor law (``law_uses_regressor``) gets, instead of ``tau = rnea(q, v, a_ref)``, the columns
    ``Y`` of the base regressor ``Y_b(q, v, v_ref, a_ref)`` (``basis`` names them among the model's
    parameters; ``unit`` and ``work`` (6, n) are its scratch), and ``lp``, the law's own parameters.
    ``scratch`` (7, n) holds ``a_ref, v_ref, tau, p, ctv, g, u_raw``: one argument, since CPython passes a
    call of more than 30 arguments as ``*args``, which numba does not inline. (``work`` is an array of its
    own: a slice of ``scratch`` would be typed non-contiguous, and compile the dynamics a second time.)
    A task-space law (``law_uses_task``) gets ``K``, the kinematics of its frames at ``(q, v)``, and ``tw``,
    the task work, whose row 0 holds the task reference (:func:`reference_at` writes it).

    Args:
        law: The law's index in :data:`lapgrasp.loop.LAWS`.
        c_theta: The controller's inertial parameters (:func:`lapgrasp.codegen.inertial_parameters`).
        basis: A regressor law's base columns among the model's parameters.
        lp: The law's own parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        z: The law's internal state.
        qd: Reference position [rad].
        vd: Reference velocity [rad/s].
        ad: Reference acceleration [rad/s^2].
        dm: The measured disturbance [N m], subtracted from the command with ``feedforward``.
        kp: The law's position gain per joint.
        kd: The law's velocity gain per joint.
        ki: The law's integral gain per joint.
        ko: Observer gain per joint [1/s].
        kb: Back-calculation gain per joint.
        lim: Effort limits per joint [N m].
        saturate: Clip the command at ``lim``.
        anti_windup: :data:`AW_NONE`, :data:`AW_CONDITIONAL` or :data:`AW_BACK_CALCULATION`.
        feedforward: Subtract ``dm`` from the command.
        inv_eps: ``1 / eps`` of the friction column ``tanh(v / eps)`` [s/rad].
        scratch: ``(7, n)``: ``a_ref, v_ref, tau, p, ctv, g, u_raw``.
        work: ``(6, n)``: the regressor's work.
        M: ``(n, n)``: ``M(q)``, written for a law that uses it.
        Y: ``(n, p_b)``: the base regressor's columns, written for a regressor law.
        unit: The regressor's parameter vector (the size of the model's parameters).
        K: The task kinematics of the law's frames.
        tw: The task work.
        u: Written: the applied command [N m].
        zdot: Written: the rate of ``z``.
    """
    n = q.shape[0]
    a_ref = scratch[0]
    v_ref = scratch[1]
    tau = scratch[2]
    p = scratch[3]
    ctv = scratch[4]
    g = scratch[5]
    u_raw = scratch[6]
    if law_uses_task(law):  # bound by the back-end
        c_kinematics(c_theta, q, v, K)
    law_acceleration(law, q, v, z, qd, vd, ad, kp, kd, ki, lp, K, tw, a_ref, v_ref)
    if law_uses_regressor(law):
        c_regressor(basis, unit, q, v, v_ref, a_ref, inv_eps, work, Y)
    else:
        c_rnea(c_theta, q, v, a_ref, tau)
    if law_uses_momentum(law):
        c_momentum(c_theta, q, v, p, ctv, g)
    law_command(law, tau, z, ko, p, v, v_ref, kd, Y, u_raw)
    for i in range(n):
        if feedforward:
            u_raw[i] = u_raw[i] - dm[i]
        x = u_raw[i]
        if saturate:  # the command before saturation is kept: anti-windup reads it
            x = lim[i] if x > lim[i] else (-lim[i] if x < -lim[i] else x)
        u[i] = x
    if z.shape[0] == 0:
        return
    if law_uses_mass(law):
        c_crba(c_theta, q, M)
    law_rate(law, u, q, v, z, qd, ki, ko, M, p, ctv, g, Y, v_ref, lp, tw, zdot)
    if anti_windup == AW_CONDITIONAL:  # no integrating further into saturation
        for i in range(n):
            if (u_raw[i] - u[i]) * zdot[i] > 0:
                zdot[i] = 0.0
    elif anti_windup == AW_BACK_CALCULATION:
        for i in range(n):
            zdot[i] += kb[i] * (u[i] - u_raw[i])


def regressor_by_columns(basis: IntArray, unit: FloatArray, q: FloatArray, v: FloatArray, vr: FloatArray,
                         ar: FloatArray, inv_eps: float, work: FloatArray, Y: FloatArray) -> None:
    """The compiled back-end's ``c_regressor``: the base regressor ``Y_b(q, v, v_r, a_r)``, column by column.

    Column ``b`` is the model's ``M(q) a_r + C(q, v) v_r + g(q)`` with parameter ``basis[b]`` set to one and
    the others zero, or, for ``basis[b]`` past the inertial parameters (``unit``'s size), a joint's damping
    (``v_r``) or friction (``tanh(v / eps)``) column (:func:`lapgrasp.parameters.physical_parameters`).

    ``rnea`` is linear in the parameters, and ``C(q, v) v_r`` is the symmetric bilinear form of
    ``C(q, v) v`` (Christoffel symbols), so by polarization
    ``Y e_j = rnea_j(q, 0, a_r) + (rnea_j(q, v + v_r, 0) - rnea_j(q, v - v_r, 0)) / 4``.
    ``work`` holds six rows of n: zero, ``v + v_r``, ``v - v_r`` and three torques.

    Args:
        basis: The base columns among the model's parameters (inertial ones, then damping, then friction).
        unit: Scratch of the size of the model's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        vr: Reference velocity ``v_r`` [rad/s].
        ar: Reference acceleration ``a_r`` [rad/s^2].
        inv_eps: ``1 / eps`` of the friction column ``tanh(v / eps)`` [s/rad].
        work: ``(6, n)`` scratch.
        Y: Written: ``(n, basis size)``, the columns.
    """
    n = q.shape[0]
    P = unit.shape[0]
    for i in range(n):
        work[0, i] = 0.0
        work[1, i] = v[i] + vr[i]
        work[2, i] = v[i] - vr[i]
    for j in range(P):
        unit[j] = 0.0
    for b in range(basis.shape[0]):
        col = basis[b]
        if col >= P:  # a joint loss: damping on v_r, friction on the measured v
            for i in range(n):
                Y[i, b] = 0.0
            if col < P + n:
                Y[col - P, b] = vr[col - P]
            else:
                Y[col - P - n, b] = math.tanh(v[col - P - n] * inv_eps)
            continue
        unit[col] = 1.0
        c_rnea(unit, q, work[0], ar, work[3])  # M a_r + g
        c_rnea(unit, q, work[1], work[0], work[4])
        c_rnea(unit, q, work[2], work[0], work[5])
        for i in range(n):
            Y[i, b] = work[3, i] + 0.25 * (work[4, i] - work[5, i])
        unit[col] = 0.0


def plant(p_theta: FloatArray, q: FloatArray, v: FloatArray, u: FloatArray, d: FloatArray,
          tool_force: bool, lossy: bool,  # noqa: FBT001 - numba-compiled, called positionally
          damping: FloatArray, friction: FloatArray, inv_eps: float, J: FloatArray, dj: FloatArray,
          tau_p: FloatArray, a: FloatArray) -> None:
    """The plant's acceleration ``a`` under ``u`` and the disturbance ``d``; ``dj`` the joint torque it felt.

    Args:
        p_theta: The plant's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        u: The applied command [N m].
        d: The disturbance: a joint torque (n) [N m] or, with ``tool_force``, a world force (3) [N].
        tool_force: ``d`` is a force at the tool frame, felt through ``J(q)^T``.
        lossy: Apply the joint damping and friction.
        damping: Viscous damping per joint [N m s/rad].
        friction: Coulomb friction per joint [N m].
        inv_eps: ``1 / eps`` of the friction's ``tanh(v / eps)`` [s/rad].
        J: ``(3, n)`` scratch: the tool frame's translational Jacobian.
        dj: Written: the joint torque of the disturbance [N m].
        tau_p: Written: the torque the plant feels [N m].
        a: Written: the acceleration [rad/s^2].
    """
    n = q.shape[0]
    if tool_force:  # J(q)^T F, the world-aligned translational Jacobian of the tool frame
        p_jacobian(p_theta, q, J)
        for i in range(n):
            dj[i] = J[0, i] * d[0] + J[1, i] * d[1] + J[2, i] * d[2]
    else:
        for i in range(n):
            dj[i] = d[i]
    for i in range(n):
        x = u[i] + dj[i]
        if lossy:
            x = x - damping[i] * v[i] - friction[i] * math.tanh(v[i] * inv_eps)
        tau_p[i] = x
    p_aba(p_theta, q, v, tau_p, a)


#: Slots of the streamed metrics of one run (see :func:`metrics_sample`).
MET_SQ = 0          # sum of e_i^2 over samples and joints
MET_MAX = 1         # max |e_i|
MET_SETTLED = 2     # max |e_i| from the settling sample on
MET_LAST_OUT = 3    # last sample with max_i |e_i| > band (-1: none)
MET_ENERGY = 4      # trapezoid of |u|^2
MET_FEEDBACK = 5    # trapezoid of |u - u_ff|^2, u_ff = rnea(q_d, v_d, a_d) on the controller's model
MET_PEAK = 6        # max |u_i|
MET_SATURATED = 7   # samples with any |u_i| at its limit
MET_PREV_U2 = 8
MET_PREV_F2 = 9
MET_DIVERGED = 10   # first sample with a non-finite error or state, or beyond DIVERGED_STATE (-1: none)
MET_NONFINITE = 11  # first sample with a non-finite q, v or error (-1: none): a run's records end before it
# a task-space law's task, measured on the plant (task_sample): the tip error |x_d - x| [m] and the RCM error [m]
MET_TIP_SQ = 12     # sum of |e_tip|^2 over samples
MET_TIP_MAX = 13    # max |e_tip|
MET_TIP_SETTLED = 14  # max |e_tip| from the settling sample on
MET_RCM_SQ = 15     # sum of the RCM error^2
MET_RCM_MAX = 16    # max RCM error (-1: no RCM)
MET_SIZE = 17
#: The columns a task-space run records past the joint ones: the tip x, y, z [m] and the RCM error [m].
TASK_RECORD = 4


def metrics_sample(met: FloatArray, k: int, dt: float, qd: FloatArray, q: FloatArray, v: FloatArray,
                   u: FloatArray, uff: FloatArray, lim: FloatArray,
                   saturate: bool,  # noqa: FBT001 - numba-compiled, called positionally
                   band: float, k_settle: int) -> None:
    """Fold sample ``k`` into the streamed metrics ``met``: the same arithmetic for one run or N.

    Args:
        met: The streamed metrics (:data:`MET_SIZE`), updated in place.
        k: The sample's index.
        dt: The sample spacing [s].
        qd: Reference position [rad].
        q: Position [rad].
        v: Velocity [rad/s].
        u: The applied command [N m].
        uff: The torque of exact tracking [N m].
        lim: Effort limits [N m].
        saturate: Count the samples at a limit.
        band: The rejection band [rad].
        k_settle: The first sample that counts as settled.
    """
    n = q.shape[0]
    emax = 0.0
    finite = True
    for i in range(n):
        e = qd[i] - q[i]
        if not (math.isfinite(e) and math.isfinite(v[i])):
            finite = False
        met[MET_SQ] += e * e
        if abs(e) > emax:
            emax = abs(e)
    if not finite:
        if met[MET_NONFINITE] < 0:
            met[MET_NONFINITE] = k
        if met[MET_DIVERGED] < 0:
            met[MET_DIVERGED] = k
        return
    if emax > met[MET_MAX]:
        met[MET_MAX] = emax
    if k >= k_settle and emax > met[MET_SETTLED]:
        met[MET_SETTLED] = emax
    if emax > band:
        met[MET_LAST_OUT] = k
    u2 = 0.0
    f2 = 0.0
    sat = False
    for i in range(n):
        u2 += u[i] * u[i]
        f = u[i] - uff[i]
        f2 += f * f
        if abs(u[i]) > met[MET_PEAK]:
            met[MET_PEAK] = abs(u[i])
        if saturate and abs(u[i]) >= lim[i] * (1 - 1e-12):
            sat = True
    if k > 0:
        met[MET_ENERGY] += 0.5 * dt * (met[MET_PREV_U2] + u2)
        met[MET_FEEDBACK] += 0.5 * dt * (met[MET_PREV_F2] + f2)
    met[MET_PREV_U2] = u2
    met[MET_PREV_F2] = f2
    if sat:
        met[MET_SATURATED] += 1


def task_metrics_sample(met: FloatArray, k: int, ex: float, ey: float, ez: float, rcm: float, k_settle: int) -> None:
    """Fold a sample's tip error and RCM error into ``met``.

    The same arithmetic for one run, N, or recorded samples.

    Args:
        met: The streamed metrics (:data:`MET_SIZE`), updated in place.
        k: The sample's index.
        ex: The tip error along x [m].
        ey: The tip error along y [m].
        ez: The tip error along z [m].
        rcm: The RCM error [m] (``nan``: no RCM).
        k_settle: The first sample that counts as settled.
    """
    e2 = ex * ex + ey * ey + ez * ez
    if not math.isfinite(e2):
        return  # the joint metrics have recorded the divergence
    e = math.sqrt(e2)
    met[MET_TIP_SQ] += e2
    if e > met[MET_TIP_MAX]:
        met[MET_TIP_MAX] = e
    if k >= k_settle and e > met[MET_TIP_SETTLED]:
        met[MET_TIP_SETTLED] = e
    if math.isfinite(rcm):
        met[MET_RCM_SQ] += rcm * rcm
        if rcm > met[MET_RCM_MAX]:
            met[MET_RCM_MAX] = rcm


def task_sample(law: int, p_theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray, lp: FloatArray,
                tref: FloatArray, k: int, y: FloatArray, met: FloatArray, k_settle: int) -> None:
    """A task-space law's task at sample ``k``, measured on the plant, folded into ``met``.

    ``y`` is the tip [m] and the RCM error [m] (``law_task_output``), folded against the task reference row ``k``.

    Args:
        law: The law's index in :data:`lapgrasp.loop.LAWS`.
        p_theta: The plant's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        K: Scratch: the plant's task kinematics.
        lp: The law's own parameters.
        tref: The task reference ``(x_d, v_d, a_d)`` per sample.
        k: The sample's index.
        y: Written: the tip [m] and the RCM error [m] (:data:`TASK_RECORD`).
        met: The streamed metrics, updated in place.
        k_settle: The first sample that counts as settled.
    """
    p_kinematics(p_theta, q, v, K)  # bound by the back-end
    law_task_output(law, K, lp, y)
    task_metrics_sample(met, k, tref[k, 0] - y[0], tref[k, 1] - y[1], tref[k, 2] - y[2], y[3], k_settle)


def reference_at(ref: FloatArray, row: int,
                 sinusoid: bool,  # noqa: FBT001 - numba-compiled, called positionally
                 amp: FloatArray, omega: FloatArray, phase: FloatArray, offset: FloatArray, t: float,
                 qd: FloatArray, vd: FloatArray, ad: FloatArray, tref: FloatArray, tw: FloatArray) -> None:
    """The joint reference and the task reference at one instant.

    The reference at row ``row`` of ``ref`` (3 n: q_d, v_d, a_d), or a sinusoid evaluated at ``t``; and the
    task reference, row ``row`` of ``tref`` (x_d, v_d, a_d), into row 0 of ``tw`` (none if ``tref`` has no
    columns).

    Args:
        ref: ``(q_d, v_d, a_d)`` per row.
        row: The row of ``ref`` and ``tref``.
        sinusoid: Evaluate ``offset + amp sin(omega t + phase)`` instead of reading ``ref``.
        amp: The sinusoid's amplitude per joint [rad].
        omega: Its frequency per joint [rad/s].
        phase: Its phase per joint [rad].
        offset: Its offset per joint [rad].
        t: The time [s].
        qd: Written: reference position [rad].
        vd: Written: reference velocity [rad/s].
        ad: Written: reference acceleration [rad/s^2].
        tref: The task reference ``(x_d, v_d, a_d)`` per row (no columns: none).
        tw: The task work; row 0 written.
    """
    n = qd.shape[0]
    for i in range(tref.shape[1]):
        tw[0, i] = tref[row, i]
    if sinusoid:
        for i in range(n):
            arg = omega[i] * t + phase[i]
            sn = math.sin(arg)
            qd[i] = offset[i] + amp[i] * sn
            vd[i] = amp[i] * omega[i] * math.cos(arg)
            ad[i] = -amp[i] * (omega[i] * omega[i]) * sn  # as references.Sinusoid: (-A) w^2 sin
    else:
        for i in range(n):
            qd[i] = ref[row, i]
            vd[i] = ref[row, n + i]
            ad[i] = ref[row, 2 * n + i]


def run(law: int, c_theta: FloatArray, p_theta: FloatArray, x0: FloatArray, nz: int, steps: int, dt: float,
        integrator: int, ratio: int, ref: FloatArray, ref_mid: FloatArray,
        sinusoid: bool,  # noqa: FBT001 - numba-compiled, called positionally
        amp: FloatArray, omega: FloatArray, phase: FloatArray, offset: FloatArray, dist: FloatArray,
        dist_mid: FloatArray, dscale: float, meas: FloatArray, kp: FloatArray, kd: FloatArray, ki: FloatArray,
        ko: FloatArray, kb: FloatArray, lim: FloatArray,
        saturate: bool, anti_windup: int, feedforward: bool,  # noqa: FBT001 - numba-compiled, called positionally
        tool_force: bool, lossy: bool,  # noqa: FBT001 - numba-compiled, called positionally
        damping: FloatArray, friction: FloatArray, inv_eps: float, band: float, k_settle: int,
        record: bool,  # noqa: FBT001 - numba-compiled, called positionally
        rec: FloatArray, met: FloatArray, basis: IntArray, lp: FloatArray, p_payload: FloatArray, k_payload: int,
        tref: FloatArray, tref_mid: FloatArray, n_frames: int, task_rows: int) -> int:
    """Run ``steps`` steps from ``x0 = (q, v, z)``; stream the metrics into ``met``, record into ``rec``.

    Args:
        law: The law's index in :data:`lapgrasp.loop.LAWS`.
        c_theta: The controller's inertial parameters.
        p_theta: The plant's inertial parameters.
        x0: Initial ``q`` (n), ``v`` (n), ``z`` (nz), concatenated.
        nz: Size of the law's internal state.
        steps: Number of plant steps.
        dt: The length of a step [s].
        integrator: :data:`EULER` (semi-implicit) or :data:`RK4`.
        ratio: 0 for a continuous-time controller, else the controller samples
            every ``ratio`` steps, holding ``u`` and advancing ``z`` by forward
            Euler over its period.
        ref: ``(q_d, v_d, a_d)`` per sample ``(steps + 1, 3 n)``; ignored when ``sinusoid``.
        ref_mid: ``(q_d, v_d, a_d)`` at the midpoints ``(steps, 3 n)`` (RK4); ignored when ``sinusoid``.
        sinusoid: Instead, the reference ``offset + amp sin(omega t + phase)``, evaluated in the loop (a study
            varies amplitude and frequency per point).
        amp: The sinusoid's amplitude per joint [rad].
        omega: The sinusoid's frequency per joint [rad/s].
        phase: The sinusoid's phase per joint [rad].
        offset: The sinusoid's offset per joint [rad].
        dist: The disturbance per sample: a joint torque (n) or, with ``tool_force``, a world force (3) at the
            tool frame.
        dist_mid: The disturbance at the midpoints (RK4).
        dscale: The factor of ``dist``, ``dist_mid`` and ``meas``.
        meas: The measured disturbance per sample (feed-forward), ``(steps + 1, n)``.
        kp: Position gain per joint.
        kd: Velocity gain per joint.
        ki: Integral gain per joint.
        ko: Observer gain per joint [1/s].
        kb: Back-calculation gain per joint.
        lim: Effort limits per joint [N m].
        saturate: Clip the command at ``lim``.
        anti_windup: :data:`AW_NONE`, :data:`AW_CONDITIONAL` or :data:`AW_BACK_CALCULATION`.
        feedforward: Subtract the measured disturbance from the command.
        tool_force: The disturbance is a world force at the tool frame.
        lossy: The plant has joint damping and friction.
        damping: The plant's viscous damping per joint [N m s/rad].
        friction: The plant's Coulomb friction per joint [N m].
        inv_eps: ``1 / eps`` of the friction's ``tanh(v / eps)`` [s/rad].
        band: The rejection band [rad].
        k_settle: The first sample that counts as settled.
        record: Whether to write ``rec`` ``(steps + 1, 9 n + nz (+ TASK_RECORD))``: ``q, v, a, u, z, d, q_d,
            v_d, a_d, u_ff`` per sample (``d`` the joint torque the plant felt, ``u_ff`` the torque of exact
            tracking on the controller's model, which the feedback energy reads) and, for a task-space law,
            the tip's position and the RCM error (:func:`task_sample`).
        rec: The records, written when ``record``.
        met: The streamed metrics (:data:`MET_SIZE`), written in place.
        basis: A regressor law's base columns among the controller's parameters; empty for the other laws.
        lp: A law's own parameters (the adaptive law's Gamma and bounds); empty for the other laws.
        p_payload: The plant's parameters from sample ``k_payload`` on (a grasped payload).
        k_payload: The sample from which the plant runs on ``p_payload`` (the step from sample k runs on them
            when ``k >= k_payload``).
        tref: A task-space law's reference ``(x_d, v_d, a_d)`` per sample ``(steps + 1, 9)``; no columns for
            the other laws.
        tref_mid: The task reference at the midpoints (RK4).
        n_frames: The number of task frames ``c_kinematics`` writes (0 for the other laws).
        task_rows: The rows of the law's task work (0 for the other laws).

    Returns:
        The number of samples run: ``steps + 1``, or fewer if the state
        became non-finite or exceeded :data:`DIVERGED_STATE` (checked at every sample).
    """
    n = kp.shape[0]
    nd = 3 if tool_force else n
    q = x0[:n].copy()
    v = x0[n:2 * n].copy()
    z = x0[2 * n:2 * n + nz].copy()
    zr = z.copy()
    scratch = np.zeros((7, n))  # control's: a_ref, v_ref, tau, p, ctv, g, u_raw
    work = np.zeros((6, n))  # the regressor's
    Y = np.zeros((n, basis.shape[0]))
    unit = np.zeros(c_theta.shape[0])
    uff = np.zeros(n)
    M = np.zeros((n, n))
    u = np.zeros(n)
    zd = np.zeros(nz)
    J = np.zeros((3, n))
    dj = np.zeros(n)
    tau_p = np.zeros(n)
    a = np.zeros(n)
    qd = np.zeros(n)
    vd = np.zeros(n)
    ad = np.zeros(n)
    d = np.zeros(nd)
    dm = np.zeros(n)
    # RK4 stages: state and rates, the command of a continuous controller, the felt disturbance
    sq = np.zeros((3, n))
    sv = np.zeros((3, n))
    sz = np.zeros((3, nz))
    sa = np.zeros((3, n))
    szd = np.zeros((3, nz))
    su = np.zeros(n)
    sdj = np.zeros(n)
    scratch_zd = np.zeros(nz)
    sacc = np.zeros(n)
    K = np.zeros((max(n_frames, 1), 6, n + 5))  # the task kinematics (codegen.source.kinematics_layout)
    tw = np.zeros((max(task_rows, 1), max(n, 9, tref.shape[1])))
    y = np.zeros(TASK_RECORD)
    return integrate(law, c_theta, p_theta, nz, steps, dt, integrator, ratio, ref, ref_mid, sinusoid, amp, omega, phase,
                     offset, dist, dist_mid, dscale, meas, kp, kd, ki, ko, kb, lim, saturate, anti_windup, feedforward,
                     tool_force, lossy, damping, friction, inv_eps, band, k_settle, record, rec, met, basis, lp,
                     p_payload, k_payload, tref, tref_mid, q, v, z, zr, scratch, work, uff, M, Y, unit, K, tw, y, u, zd,
                     J, dj, tau_p, a, qd, vd, ad, d, dm, sq, sv, sz, sa, szd, su, sdj, scratch_zd, sacc)


def integrate(  # noqa: C901 - the numba-compiled loop, kept in one piece for speed (every helper inlined)
        law: int, c_theta: FloatArray, p_theta: FloatArray, nz: int, steps: int, dt: float, integrator: int,
        ratio: int, ref: FloatArray, ref_mid: FloatArray,
        sinusoid: bool,  # noqa: FBT001 - numba-compiled, called positionally
        amp: FloatArray, omega: FloatArray, phase: FloatArray, offset: FloatArray, dist: FloatArray,
        dist_mid: FloatArray, dscale: float, meas: FloatArray, kp: FloatArray, kd: FloatArray, ki: FloatArray,
        ko: FloatArray, kb: FloatArray, lim: FloatArray,
        saturate: bool, anti_windup: int, feedforward: bool,  # noqa: FBT001 - numba-compiled, called positionally
        tool_force: bool, lossy: bool,  # noqa: FBT001 - numba-compiled, called positionally
        damping: FloatArray, friction: FloatArray, inv_eps: float, band: float, k_settle: int,
        record: bool,  # noqa: FBT001 - numba-compiled, called positionally
        rec: FloatArray, met: FloatArray, basis: IntArray, lp: FloatArray, p_payload: FloatArray, k_payload: int,
        tref: FloatArray, tref_mid: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, zr: FloatArray,
        scratch: FloatArray, work: FloatArray, uff: FloatArray, M: FloatArray, Y: FloatArray, unit: FloatArray,
        K: FloatArray, tw: FloatArray, y: FloatArray, u: FloatArray, zd: FloatArray, J: FloatArray, dj: FloatArray,
        tau_p: FloatArray, a: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray, d: FloatArray,
        dm: FloatArray, sq: FloatArray, sv: FloatArray, sz: FloatArray, sa: FloatArray, szd: FloatArray,
        su: FloatArray, sdj: FloatArray, scratch_zd: FloatArray, sacc: FloatArray) -> int:
    """The steps of :func:`run` on the state and scratch arrays it allocated (``q, v, z`` hold the initial state).

    Nothing here allocates: the compiled back-end compiles this function without numba's reference
    counting and inlines every helper into it, so a step is the arithmetic and the dynamics alone.

    Args:
        law: The law's index.
        c_theta: The controller's inertial parameters.
        p_theta: The plant's inertial parameters.
        nz: Size of the law's internal state.
        steps: Number of plant steps.
        dt: The length of a step [s].
        integrator: :data:`EULER` or :data:`RK4`.
        ratio: The controller's period in steps (0: continuous).
        ref: The joint reference per sample.
        ref_mid: The joint reference at the midpoints.
        sinusoid: Evaluate a sinusoid reference instead.
        amp: The sinusoid's amplitude per joint [rad].
        omega: The sinusoid's frequency per joint [rad/s].
        phase: The sinusoid's phase per joint [rad].
        offset: The sinusoid's offset per joint [rad].
        dist: The disturbance per sample.
        dist_mid: The disturbance at the midpoints.
        dscale: The factor of the disturbance.
        meas: The measured disturbance per sample.
        kp: Position gain per joint.
        kd: Velocity gain per joint.
        ki: Integral gain per joint.
        ko: Observer gain per joint [1/s].
        kb: Back-calculation gain per joint.
        lim: Effort limits per joint [N m].
        saturate: Clip the command at ``lim``.
        anti_windup: The anti-windup mode (``AW_*``).
        feedforward: Subtract the measured disturbance from the command.
        tool_force: The disturbance is a world force at the tool frame.
        lossy: The plant has joint damping and friction.
        damping: The plant's viscous damping per joint [N m s/rad].
        friction: The plant's Coulomb friction per joint [N m].
        inv_eps: ``1 / eps`` of the friction's ``tanh(v / eps)`` [s/rad].
        band: The rejection band [rad].
        k_settle: The first sample that counts as settled.
        record: Whether to write ``rec``.
        rec: The records.
        met: The streamed metrics.
        basis: A regressor law's base columns.
        lp: The law's own parameters.
        p_payload: The plant's parameters from sample ``k_payload`` on.
        k_payload: The sample the plant grasps its payload at.
        tref: The task reference per sample.
        tref_mid: The task reference at the midpoints.
        q: The position [rad], initial, then stepped.
        v: The velocity [rad/s], initial, then stepped.
        z: The law's internal state, initial, then stepped.
        zr: The state that produced the command held (a sampled controller).
        scratch: :func:`control`'s ``(7, n)``.
        work: The regressor's ``(6, n)``.
        uff: The torque of exact tracking [N m].
        M: ``M(q)``, ``(n, n)``.
        Y: The base regressor's columns.
        unit: The regressor's parameter vector.
        K: The task kinematics.
        tw: The task work.
        y: The measured task (:func:`task_sample`).
        u: The applied command [N m].
        zd: The rate of ``z``.
        J: The tool frame's translational Jacobian.
        dj: The joint torque of the disturbance [N m].
        tau_p: The torque the plant feels [N m].
        a: The acceleration [rad/s^2].
        qd: The reference position [rad].
        vd: The reference velocity [rad/s].
        ad: The reference acceleration [rad/s^2].
        d: The disturbance at the instant.
        dm: The measured disturbance at the instant [N m].
        sq: RK4 stages' positions, ``(3, n)``.
        sv: RK4 stages' velocities, ``(3, n)``.
        sz: RK4 stages' internal states, ``(3, nz)``.
        sa: RK4 stages' accelerations, ``(3, n)``.
        szd: RK4 stages' rates of ``z``, ``(3, nz)``.
        su: A stage's command.
        sdj: A stage's felt disturbance.
        scratch_zd: A stage's rate of ``z``.
        sacc: A stage's acceleration.

    Returns:
        The number of samples run (:func:`run`).
    """
    n = q.shape[0]
    nd = d.shape[0]
    for i in range(MET_SIZE):
        met[i] = 0.0
    met[MET_LAST_OUT] = -1.0
    met[MET_DIVERGED] = -1.0
    met[MET_NONFINITE] = -1.0
    met[MET_RCM_MAX] = -1.0
    task = law_uses_task(law)
    hc = dt * max(ratio, 1)
    h2 = dt / 2
    h3 = dt / 3
    h6 = dt / 6
    count = 0
    for k in range(steps + 1):
        tk = k * dt
        reference_at(ref, k, sinusoid, amp, omega, phase, offset, tk, qd, vd, ad, tref, tw)
        for i in range(nd):
            d[i] = dist[k, i] * dscale
        if feedforward:
            for i in range(n):
                dm[i] = meas[k, i] * dscale
        # one call site per helper: the compiled back-end inlines each site, and every copy costs compile time
        if ratio == 0 or k % ratio == 0:
            control(law, c_theta, basis, lp, q, v, z, qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate, anti_windup,
                    feedforward, inv_eps, scratch, work, M, Y, unit, K, tw, u, zd)
            if ratio > 0:
                for i in range(nz):  # record the z that produced the command being applied
                    zr[i] = z[i]
                    z[i] += hc * zd[i]
        pt = p_theta if k < k_payload else p_payload  # the plant grasps the payload at sample k_payload
        plant(pt, q, v, u, d, tool_force, lossy, damping, friction, inv_eps, J, dj, tau_p, a)
        c_rnea(c_theta, qd, vd, ad, uff)  # the torque of exact tracking, for the feedback energy
        metrics_sample(met, k, dt, qd, q, v, u, uff, lim, saturate, band, k_settle)
        if task:
            task_sample(law, pt, q, v, K, lp, tref, k, y, met, k_settle)
        if record:
            for i in range(n):
                rec[k, i] = q[i]
                rec[k, n + i] = v[i]
                rec[k, 2 * n + i] = a[i]
                rec[k, 3 * n + i] = u[i]
                rec[k, 4 * n + nz + i] = dj[i]
                rec[k, 5 * n + nz + i] = qd[i]
                rec[k, 6 * n + nz + i] = vd[i]
                rec[k, 7 * n + nz + i] = ad[i]
                rec[k, 8 * n + nz + i] = uff[i]
            for i in range(nz):
                rec[k, 4 * n + i] = z[i] if ratio == 0 else zr[i]
            if task:
                for i in range(TASK_RECORD):
                    rec[k, 9 * n + nz + i] = y[i]
        count = k + 1
        total = 0.0  # every sample, the last one too: a run that blows up in its last steps is caught
        for i in range(n):
            total += abs(q[i]) + abs(v[i])
        if not total < DIVERGED_STATE:  # non-finite, or beyond anything physical
            if met[MET_DIVERGED] < 0:
                met[MET_DIVERGED] = k
            break
        if k == steps:
            break
        if integrator == EULER:
            for i in range(n):
                v[i] += dt * a[i]
                q[i] += dt * v[i]
            if ratio == 0:
                for i in range(nz):
                    z[i] += dt * zd[i]
            continue
        # classical RK4: stage s uses the previous stage's rates
        for s in range(3):
            step = dt if s == 2 else h2
            for i in range(n):
                sq[s, i] = q[i] + step * (v[i] if s == 0 else sv[s - 1, i])
                sv[s, i] = v[i] + step * (a[i] if s == 0 else sa[s - 1, i])
            end = s == 2  # the last stage is at the step's end, the others at its midpoint
            row = k + 1 if end else k
            reference_at(ref if end else ref_mid, row, sinusoid, amp, omega, phase, offset,
                         (k + 1) * dt if end else tk + h2, qd, vd, ad, tref if end else tref_mid, tw)
            stage_dist = dist if end else dist_mid
            for i in range(nd):
                d[i] = stage_dist[row, i] * dscale
            if ratio == 0:
                for i in range(nz):
                    sz[s, i] = z[i] + step * (zd[i] if s == 0 else szd[s - 1, i])
                control(law, c_theta, basis, lp, sq[s], sv[s], sz[s], qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate,
                        anti_windup, feedforward, inv_eps, scratch, work, M, Y, unit, K, tw, su, scratch_zd)
                for i in range(nz):
                    szd[s, i] = scratch_zd[i]
            else:
                for i in range(n):  # a sampled controller's command is held over the step
                    su[i] = u[i]
            plant(pt, sq[s], sv[s], su, d, tool_force, lossy, damping, friction, inv_eps, J, sdj, tau_p, sacc)
            for i in range(n):
                sa[s, i] = sacc[i]
        for i in range(n):
            q[i] += h6 * (v[i] + sv[2, i]) + h3 * (sv[0, i] + sv[1, i])
            v[i] += h6 * (a[i] + sa[2, i]) + h3 * (sa[0, i] + sa[1, i])
        if ratio == 0:
            for i in range(nz):
                z[i] += h6 * (zd[i] + szd[2, i]) + h3 * (szd[0, i] + szd[1, i])
    return count


def run_batch(law: int, c_theta: FloatArray, p_theta: FloatArray, x0: FloatArray, nz: int, steps: int, dt: float,
              integrator: int, ratio: int, ref: FloatArray, ref_mid: FloatArray,
              sinusoid: bool,  # noqa: FBT001 - numba-compiled, called positionally
              amp: FloatArray, omega: FloatArray, phase: FloatArray, offset: FloatArray, dist: FloatArray,
              dist_mid: FloatArray, dscale: FloatArray, meas: FloatArray, kp: FloatArray, kd: FloatArray,
              ki: FloatArray, ko: FloatArray, kb: FloatArray, lim: FloatArray,
              saturate: bool, anti_windup: int, feedforward: bool,  # noqa: FBT001 - numba-compiled, called positionally
              tool_force: bool, lossy: bool,  # noqa: FBT001 - numba-compiled, called positionally
              damping: FloatArray, friction: FloatArray, inv_eps: float, band: float, k_settle: int,
              record: bool,  # noqa: FBT001 - numba-compiled, called positionally
              rec: FloatArray, met: FloatArray, basis: IntArray, lp: FloatArray, p_payload: FloatArray,
              k_payload: int, tref: FloatArray, tref_mid: FloatArray, n_frames: int, task_rows: int,
              counts: IntArray) -> None:
    """:func:`run` for N points at once, one parallel region: row ``j`` of every per-point array is point j.

    Per point: ``c_theta`` (N, parameters), ``x0`` (N, 2 n + nz), ``amp``, ``omega`` (N, n), ``dscale`` (N,),
    ``kp ... lim`` (N, n), ``rec`` (N, steps + 1, width) when ``record`` (else (N, 1, width)),
    ``met`` (N, MET_SIZE), ``lp`` (N, law parameters), ``p_payload`` (N, parameters), ``counts`` (N,).
    Shared: the rest.
    Each point's arithmetic is that of a single :func:`run`, whatever N.

    Args:
        law: The law's index in :data:`lapgrasp.loop.LAWS`.
        c_theta: Per point: the controller's inertial parameters, ``(N, parameters)``.
        p_theta: The plant's inertial parameters.
        x0: Per point: the initial ``(q, v, z)``, ``(N, 2 n + nz)``.
        nz: Size of the law's internal state.
        steps: Number of plant steps.
        dt: The length of a step [s].
        integrator: :data:`EULER` or :data:`RK4`.
        ratio: The controller's period in steps (0: continuous).
        ref: The joint reference per sample.
        ref_mid: The joint reference at the midpoints.
        sinusoid: Evaluate a sinusoid reference instead.
        amp: Per point: the sinusoid's amplitude [rad], ``(N, n)``.
        omega: Per point: the sinusoid's frequency [rad/s], ``(N, n)``.
        phase: The sinusoid's phase per joint [rad].
        offset: The sinusoid's offset per joint [rad].
        dist: The disturbance per sample.
        dist_mid: The disturbance at the midpoints.
        dscale: Per point: the factor of the disturbance, ``(N,)``.
        meas: The measured disturbance per sample.
        kp: Per point: position gain, ``(N, n)``.
        kd: Per point: velocity gain, ``(N, n)``.
        ki: Per point: integral gain, ``(N, n)``.
        ko: Per point: observer gain [1/s], ``(N, n)``.
        kb: Per point: back-calculation gain, ``(N, n)``.
        lim: Per point: effort limits [N m], ``(N, n)``.
        saturate: Clip the command at ``lim``.
        anti_windup: The anti-windup mode (``AW_*``).
        feedforward: Subtract the measured disturbance from the command.
        tool_force: The disturbance is a world force at the tool frame.
        lossy: The plant has joint damping and friction.
        damping: The plant's viscous damping per joint [N m s/rad].
        friction: The plant's Coulomb friction per joint [N m].
        inv_eps: ``1 / eps`` of the friction's ``tanh(v / eps)`` [s/rad].
        band: The rejection band [rad].
        k_settle: The first sample that counts as settled.
        record: Whether to write ``rec``.
        rec: Per point: the records, ``(N, steps + 1, width)`` (``(N, 1, width)`` unless ``record``).
        met: Per point: the streamed metrics, ``(N, MET_SIZE)``.
        basis: A regressor law's base columns.
        lp: Per point: the law's own parameters, ``(N, law parameters)``.
        p_payload: Per point: the plant's parameters once it holds a payload, ``(N, parameters)``.
        k_payload: The sample the plant grasps its payload at.
        tref: The task reference per sample.
        tref_mid: The task reference at the midpoints.
        n_frames: The number of task frames.
        task_rows: The rows of the law's task work.
        counts: Written per point: the number of samples run, ``(N,)``.
    """
    for j in prange(kp.shape[0]):  # numba's prange, or range on the reference back-end
        counts[j] = run(law, c_theta[j], p_theta, x0[j], nz, steps, dt, integrator, ratio, ref, ref_mid, sinusoid,
                        amp[j], omega[j], phase, offset, dist, dist_mid, dscale[j], meas, kp[j], kd[j], ki[j], ko[j],
                        kb[j], lim[j], saturate, anti_windup, feedforward, tool_force, lossy, damping, friction,
                        inv_eps, band, k_settle, record, rec[j], met[j], basis, lp[j], p_payload[j], k_payload, tref,
                        tref_mid, n_frames, task_rows)
