"""The closed loop, written once: a controller law, saturation, anti-windup and the plant, stepped in time.

This file is the loop's one definition. It is ordinary Python over numpy
arrays that numba's nopython mode also compiles, and it reads names that are
not defined here; each back-end binds them, per run (:mod:`lapgrasp.loop`):

- the run's one law (:mod:`lapgrasp.controllers.pd` gives the interface), its functions bound as
  ``law_acceleration``, ``law_command``, ``law_rate`` and, for a task-space law, ``law_output``;
- the run's constants (:mod:`lapgrasp.loop.options`, ``VARIANT_NAMES``): the law's flags ``USES_MASS``,
  ``USES_MOMENTUM``, ``USES_REGRESSOR``, ``USES_TASK``, the sizes ``N`` (joints), ``NZ`` (the law's state),
  ``N_FRAMES`` and ``TASK_ROWS`` (a task-space law's frames and work rows). The compiled back-end writes
  them as module constants, which numba folds: another law's code is not compiled, and one compile serves
  one (model geometry, law), every option of it. The options (``shared``'s ``O_*`` slots: the integrator,
  saturation, anti-windup, feed-forward, a tool force, joint losses, a sinusoid reference evaluated in the
  loop, recording) stay run-time values: folded, each combination was one more compile (42 on Section 5
  alone), for branches a CPU predicts at no measurable cost;
- the controller's model: ``c_rnea(theta, q, v, a, tau)``, ``c_crba(theta, q, M)``,
  ``c_momentum(theta, q, v, p, ctv, g)`` (``p = M v``, ``ctv = C^T v``, ``g``) and, for a
  regressor law, ``c_regressor(basis, unit, q, v, v_r, a_r, inv_eps, work, Y)``, the base
  columns of ``Y(q, v, v_r, a_r)`` (:func:`regressor_by_columns` on the compiled back-end) and, for a
  task-space law, ``c_kinematics(theta, q, v, K)``, the kinematics of the task frames
  (:func:`lapgrasp.codegen.source.kinematics_layout`);
- the plant's components (:mod:`lapgrasp.loop.components`): slot ``i``'s ``pc<i>_force(q, v, x, pp, u, tau)``
  and ``pc<i>_rate(q, v, x, pp, u, xdot)``, for ``i < N_COMPONENTS``, the rigid body's
  (:mod:`lapgrasp.plant.rigid`) first; their states are ``x``'s columns ``PC<i>_X`` to ``PC<i+1>_X`` (``NX``
  in all) and their parameters ``pp``'s ``PC<i>_P`` to ``PC<i+1>_P``; ``COMMAND_AT_JOINTS``: no component
  takes the command, so it acts on the joints; ``SENSE_SLOT``: the slot whose ``pc<i>_sense(q, v, x, pp, qs,
  vs)`` gives the joint state the controller measures (a transmission's motor encoders), or -1: the joints';
- the plant's model: ``p_aba(theta, q, v, tau, a)``, ``p_jacobian(theta, q, J)``,
  the translational rows of the tool frame's world-aligned Jacobian, and, for a task-space law,
  ``p_kinematics``, the plant's task kinematics, on which ``law_output(K, lp, y)`` measures
  the task (the tip and the RCM error) that the loop streams into its task metrics. The plant's
  ``theta`` switches to ``p_payload`` from sample ``k_payload`` on (a grasped payload).

What a study varies per point stays a run-time input, grouped in a few arrays and tuples: the gains
(``gains``, rows :data:`G_KP` ... :data:`G_LIM`), the models' ``theta``, the law's own parameters ``lp``, the
sinusoid's amplitude and frequency (``sine``), the disturbance's scale and the initial state; and so do
what the points share (:func:`run`'s ``shared``): the plant's parameters, the sampled signals, the number of
steps, the step, the control ratio, the metrics' band and settling sample, the payload's sample.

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
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    # lapgrasp.loop pastes this file's body into a generated module: the imports are absolute
    from lapgrasp._typing import FloatArray, IntArray

    # The names each back-end binds (lapgrasp.loop), declared for the type checker only: at run time
    # they stay undefined here, and nothing shadows the bindings (the values here are never read).
    USES_MASS: bool = False
    USES_MOMENTUM: bool = False
    USES_REGRESSOR: bool = False
    USES_TASK: bool = False
    N: int = 0
    NZ: int = 0
    N_FRAMES: int = 0
    TASK_ROWS: int = 0
    NX: int = 0
    N_COMPONENTS: int = 0
    COMMAND_AT_JOINTS: bool = True
    SENSE_SLOT: int = -1
    #: the plant components' first column in x and in pp, per slot, and the end of the last
    PC0_X = PC1_X = PC2_X = PC3_X = PC0_P = PC1_P = PC2_P = PC3_P = 0
    #: the record's first column of each field (lapgrasp.loop.layout)
    R_Q = R_V = R_A = R_U = R_Z = R_X = R_D = R_Q_REF = R_V_REF = R_A_REF = R_U_FF = R_TIP = R_RCM_ERROR = 0

    def law_acceleration(q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray,
                         lp: FloatArray, K: FloatArray, tw: FloatArray) -> None:
        """The law's :func:`lapgrasp.controllers.pd.acceleration`."""

    def law_command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray,
                    u: FloatArray) -> None:
        """The law's :func:`lapgrasp.controllers.pd.command`."""

    def law_rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray,
                 M: FloatArray, Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
        """The law's :func:`lapgrasp.controllers.pd.rate`."""

    def law_output(K: FloatArray, lp: FloatArray, y: FloatArray) -> None:
        """A task-space law's :func:`lapgrasp.controllers.task_space.output`."""

    def pc0_force(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray,
                  tau: FloatArray) -> None:
        """Slot 0's component's :func:`lapgrasp.plant.rigid.force` (slots 1 and 2 alike)."""

    def pc0_rate(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray,
                 xdot: FloatArray) -> None:
        """Slot 0's component's :func:`lapgrasp.plant.rigid.rate` (slots 1 and 2 alike)."""

    def pc0_sense(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, qs: FloatArray,
                  vs: FloatArray) -> None:
        """Slot 0's component's ``sense``: the joint state the controller measures (slots 1 and 2 alike)."""

    pc1_force = pc2_force = pc0_force
    pc1_rate = pc2_rate = pc0_rate
    pc1_sense = pc2_sense = pc0_sense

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

    #: The options (``O_*``), whole numbers.
    Options = tuple[int, int, int, int, int, int, int]
    #: What the points of a run share (:func:`run`): the plant's parameters, a regressor law's base columns,
    #: the joints' constants ``(J_SIZE, n)``, the signals ``(ref, ref_mid, dist, dist_mid, meas, tref,
    #: tref_mid)``, the scalars (``S_*``) and the options (``O_*``).
    SharedInputs = tuple[FloatArray, IntArray, FloatArray,
                         tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
                         tuple[int, float, float, float, int, int, int], Options]

EULER = 0
RK4 = 1
#: |q| + |v| summed over joints beyond which a run has diverged, whatever the arithmetic still returns
#: (a computed-torque law cancels its own huge terms, so an unstable loop need not overflow).
DIVERGED_STATE = 1e12
AW_NONE = 0
AW_CONDITIONAL = 1
AW_BACK_CALCULATION = 2

#: Rows of a point's ``gains`` ``(G_SIZE, n)``: K_P, K_D, K_I, the observer's K_O, back-calculation's K_B,
#: the effort limit [N m].
G_KP, G_KD, G_KI, G_KO, G_KB, G_LIM = 0, 1, 2, 3, 4, 5
G_SIZE = 6
#: Rows of the joints' constants ``joint`` ``(J_SIZE, n)``: the sinusoid's phase [rad] and offset [rad].
J_PHASE, J_OFFSET = 0, 1
J_SIZE = 2
#: Rows of the loop's work vectors ``w`` ``(W_SIZE, n)``, each written and read by index (a row of a
#: C-ordered array is contiguous, so the compiled dynamics see the one array type they were compiled for).
#: control's: the reference acceleration and velocity, rnea's torque, the momentum terms, the raw command;
W_AREF, W_VREF, W_TAU, W_P, W_CTV, W_G, W_URAW = 0, 1, 2, 3, 4, 5, 6
#: the reference and the measured disturbance at the instant; the torque of exact tracking;
W_QD, W_VD, W_AD, W_DM, W_UFF = 7, 8, 9, 10, 11
#: the state, the command, the felt disturbance, the torque the plant feels, the acceleration;
W_Q, W_V, W_U, W_DJ, W_TAUP, W_A = 12, 13, 14, 15, 16, 17
#: an RK4 stage's command, felt disturbance and acceleration; the three stages' q, v and a (3 rows each).
W_SU, W_SDJ, W_SACC, W_SQ, W_SV, W_SA = 18, 19, 20, 21, 24, 27
#: the joint state the controller measures, when a component senses it (``SENSE_SLOT``).
W_QS, W_VS = 30, 31
W_SIZE = 32
#: Rows of the law's state vectors ``zw`` ``(Z_SIZE, nz)``: z, the z that produced the held command, its rate,
#: a stage's rate, the three stages' z and rates (3 rows each).
Z_Z, Z_ZR, Z_ZD, Z_SZDOT, Z_SZ, Z_SZD = 0, 1, 2, 3, 4, 7
Z_SIZE = 10
#: Rows of the plant components' state vectors ``xw`` ``(X_SIZE, NX)``: x, its rate, a stage's rate, the three
#: stages' x and rates (3 rows each).
X_X, X_XD, X_SXDOT, X_SX, X_SXD = 0, 1, 2, 3, 6
X_SIZE = 9
#: Slots of ``shared``'s scalars: steps, dt [s], 1/eps of the friction [s/rad], the band [rad], the settling
#: sample, the payload's sample, the control ratio (0: continuous).
S_STEPS, S_DT, S_INV_EPS, S_BAND, S_K_SETTLE, S_K_PAYLOAD, S_RATIO = 0, 1, 2, 3, 4, 5, 6
#: Slots of ``shared``'s options (whole numbers): the integrator (:data:`EULER`, :data:`RK4`), saturation,
#: anti-windup (``AW_*``), feed-forward of the measured disturbance, a tool force (the disturbance is a world
#: force at the tool frame), a sinusoid reference evaluated in the loop, recording.
O_INTEGRATOR, O_SATURATE, O_ANTI_WINDUP, O_FEEDFORWARD, O_TOOL_FORCE, O_SINUSOID, O_RECORD = range(7)


def control(c_theta: FloatArray, basis: IntArray, lp: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray,
            gains: FloatArray, inv_eps: float, w: FloatArray,
            mats: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
            opts: Options, u: FloatArray, zdot: FloatArray) -> None:
    """The law at one state, on the controller's model ``c_theta``.

    Writes the applied command ``u`` and the rate ``zdot`` of ``z``. The reference is ``w``'s rows
    :data:`W_QD`, :data:`W_VD`, :data:`W_AD`, the measured disturbance (subtracted with ``O_FEEDFORWARD``)
    row :data:`W_DM`; rows :data:`W_AREF` ... :data:`W_URAW` are this function's work.

    A regressor law (``USES_REGRESSOR``) gets, instead of ``tau = rnea(q, v, a_ref)``, the columns
    ``Y`` of the base regressor ``Y_b(q, v, v_ref, a_ref)`` (``basis`` names them among the model's
    parameters; ``unit`` and ``work`` (6, n) are its scratch), and ``lp``, the law's own parameters.
    A task-space law (``USES_TASK``) gets ``K``, the kinematics of its frames at ``(q, v)``, and ``tw``,
    the task work, whose row 0 holds the task reference (:func:`reference_at` writes it).

    Args:
        c_theta: The controller's inertial parameters (:func:`lapgrasp.codegen.inertial_parameters`).
        basis: A regressor law's base columns among the model's parameters.
        lp: The law's own parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        z: The law's internal state.
        gains: ``(G_SIZE, n)``: the gains and the effort limits (rows ``G_*``).
        inv_eps: ``1 / eps`` of the friction column ``tanh(v / eps)`` [s/rad].
        w: ``(W_SIZE, n)``: the work vectors (rows ``W_*``).
        mats: ``(M, Y, unit, work, K, tw)``: ``M(q)`` ``(n, n)``, written for a law that uses it; the
            base regressor's columns ``(n, p_b)``; the regressor's parameter vector and its ``(6, n)`` work;
            the task kinematics of the law's frames; the task work.
        opts: The options (``O_*``): saturation, anti-windup, feed-forward.
        u: Written: the applied command [N m].
        zdot: Written: the rate of ``z``.
    """
    M, Y, unit, work, K, tw = mats
    a_ref = w[W_AREF]
    v_ref = w[W_VREF]
    p = w[W_P]
    ctv = w[W_CTV]
    g = w[W_G]
    u_raw = w[W_URAW]
    lim = gains[G_LIM]
    if USES_TASK:  # bound by the back-end, as every upper-case name here
        c_kinematics(c_theta, q, v, K)
    law_acceleration(q, v, z, w, gains, lp, K, tw)  # writes a_ref (and a regressor law's v_ref) into w
    if USES_REGRESSOR:
        c_regressor(basis, unit, q, v, v_ref, a_ref, inv_eps, work, Y)
    else:
        c_rnea(c_theta, q, v, a_ref, w[W_TAU])
    if USES_MOMENTUM:
        c_momentum(c_theta, q, v, p, ctv, g)
    law_command(v, z, w, gains, Y, u_raw)
    for i in range(N):
        if opts[O_FEEDFORWARD]:
            u_raw[i] = u_raw[i] - w[W_DM, i]
        x = u_raw[i]
        if opts[O_SATURATE]:  # the command before saturation is kept: anti-windup reads it
            x = lim[i] if x > lim[i] else (-lim[i] if x < -lim[i] else x)
        u[i] = x
    if NZ == 0:
        return
    if USES_MASS:
        c_crba(c_theta, q, M)
    law_rate(u, q, v, z, w, gains, M, Y, lp, tw, zdot)
    if opts[O_ANTI_WINDUP] == AW_CONDITIONAL:  # no integrating further into saturation
        for i in range(N):
            if (u_raw[i] - u[i]) * zdot[i] > 0:
                zdot[i] = 0.0
    elif opts[O_ANTI_WINDUP] == AW_BACK_CALCULATION:
        kb = gains[G_KB]
        for i in range(N):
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


def plant(p_theta: FloatArray, q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray,
          d: FloatArray, opts: Options, J: FloatArray, dj: FloatArray, tau_p: FloatArray, a: FloatArray,
          xdot: FloatArray) -> None:
    """The plant's acceleration ``a`` and its components' state rate ``xdot`` under ``u`` and the disturbance ``d``.

    The joint torque is the disturbance's (``dj``, written), the command's unless a component takes it
    (``COMMAND_AT_JOINTS``), and each component's (:func:`plant_force`); the rigid body's dynamics turn it into
    ``a``. With ``O_TOOL_FORCE``, ``d`` is a world force at the tool frame, felt through ``J(q)^T``.

    Args:
        p_theta: The plant's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        x: The components' state.
        pp: The components' parameters.
        u: The applied command [N m].
        d: The disturbance: a joint torque (n) [N m] or, with ``O_TOOL_FORCE``, a world force (3) [N].
        opts: The options (``O_*``): a tool force.
        J: ``(3, n)`` scratch: the tool frame's translational Jacobian.
        dj: Written: the joint torque of the disturbance [N m].
        tau_p: Written: the torque the plant feels [N m].
        a: Written: the acceleration [rad/s^2].
        xdot: Written: the rate of ``x``.
    """
    if opts[O_TOOL_FORCE]:  # J(q)^T F, the world-aligned translational Jacobian of the tool frame
        p_jacobian(p_theta, q, J)
        for i in range(N):
            dj[i] = J[0, i] * d[0] + J[1, i] * d[1] + J[2, i] * d[2]
    else:
        for i in range(N):
            dj[i] = d[i]
    for i in range(N):
        tau_p[i] = u[i] + dj[i] if COMMAND_AT_JOINTS else dj[i]
    plant_force(q, v, x, pp, u, tau_p)
    p_aba(p_theta, q, v, tau_p, a)
    if NX > 0:
        plant_rate(q, v, x, pp, u, xdot)


def plant_force(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, tau: FloatArray) -> None:
    """Each component's joint torque added to ``tau`` [N m], slot by slot (:mod:`lapgrasp.loop.components`).

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The components' state.
        pp: The components' parameters.
        u: The applied command [N m].
        tau: The joint torque, added to.
    """
    pc0_force(q, v, x[PC0_X:PC1_X], pp[PC0_P:PC1_P], u, tau)  # the rigid body's
    if N_COMPONENTS > 1:
        pc1_force(q, v, x[PC1_X:PC2_X], pp[PC1_P:PC2_P], u, tau)
    if N_COMPONENTS > 2:
        pc2_force(q, v, x[PC2_X:PC3_X], pp[PC2_P:PC3_P], u, tau)


def measured(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, w: FloatArray) -> None:
    """The joint state the controller measures into ``w``'s rows :data:`W_QS`, :data:`W_VS`: the sensing slot's.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The components' state.
        pp: The components' parameters.
        w: The work vectors; rows ``W_QS``, ``W_VS`` written.
    """
    if SENSE_SLOT == 0:
        pc0_sense(q, v, x[PC0_X:PC1_X], pp[PC0_P:PC1_P], w[W_QS], w[W_VS])
    elif SENSE_SLOT == 1:
        pc1_sense(q, v, x[PC1_X:PC2_X], pp[PC1_P:PC2_P], w[W_QS], w[W_VS])
    elif SENSE_SLOT == 2:
        pc2_sense(q, v, x[PC2_X:PC3_X], pp[PC2_P:PC3_P], w[W_QS], w[W_VS])


def plant_rate(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, xdot: FloatArray) -> None:
    """Each component's state rate into its columns of ``xdot``, slot by slot.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The components' state.
        pp: The components' parameters.
        u: The applied command [N m].
        xdot: Written: the rate of ``x``.
    """
    if PC1_X > PC0_X:
        pc0_rate(q, v, x[PC0_X:PC1_X], pp[PC0_P:PC1_P], u, xdot[PC0_X:PC1_X])
    if N_COMPONENTS > 1 and PC2_X > PC1_X:
        pc1_rate(q, v, x[PC1_X:PC2_X], pp[PC1_P:PC2_P], u, xdot[PC1_X:PC2_X])
    if N_COMPONENTS > 2 and PC3_X > PC2_X:
        pc2_rate(q, v, x[PC2_X:PC3_X], pp[PC2_P:PC3_P], u, xdot[PC2_X:PC3_X])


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


def task_sample(p_theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray, lp: FloatArray,
                tref: FloatArray, k: int, y: FloatArray, met: FloatArray, k_settle: int) -> None:
    """A task-space law's task at sample ``k``, measured on the plant, folded into ``met``.

    ``y`` is the tip [m] and the RCM error [m] (``law_output``), folded against the task reference row ``k``.

    Args:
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
    law_output(K, lp, y)
    task_metrics_sample(met, k, tref[k, 0] - y[0], tref[k, 1] - y[1], tref[k, 2] - y[2], y[3], k_settle)


def reference_at(ref: FloatArray, row: int, sine: FloatArray, joint: FloatArray, t: float, w: FloatArray,
                 tref: FloatArray, tw: FloatArray, sinusoid: int) -> None:
    """The joint reference and the task reference at one instant.

    The reference at row ``row`` of ``ref`` (3 n: q_d, v_d, a_d), or, with ``O_SINUSOID``, a sinusoid evaluated
    at ``t``, into ``w``'s rows :data:`W_QD`, :data:`W_VD`, :data:`W_AD`; and, for a task-space law, the task
    reference, row ``row`` of ``tref`` (x_d, v_d, a_d), into row 0 of ``tw``.

    Args:
        ref: ``(q_d, v_d, a_d)`` per row.
        row: The row of ``ref`` and ``tref``.
        sine: ``(2, n)``: the sinusoid's amplitude [rad] and frequency [rad/s] per joint.
        joint: ``(J_SIZE, n)``: the sinusoid's phase [rad] and offset [rad] per joint among the joints' constants.
        t: The time [s].
        w: The work vectors; rows ``W_QD``, ``W_VD``, ``W_AD`` written.
        tref: The task reference ``(x_d, v_d, a_d)`` per row.
        tw: The task work; row 0 written.
        sinusoid: Evaluate the sinusoid (``O_SINUSOID``) instead of reading ``ref``.
    """
    if USES_TASK:
        for i in range(tref.shape[1]):
            tw[0, i] = tref[row, i]
    if sinusoid:
        for i in range(N):
            amp = sine[0, i]
            omega = sine[1, i]
            arg = omega * t + joint[J_PHASE, i]
            sn = math.sin(arg)
            w[W_QD, i] = joint[J_OFFSET, i] + amp * sn
            w[W_VD, i] = amp * omega * math.cos(arg)
            w[W_AD, i] = -amp * (omega * omega) * sn  # as references.Sinusoid: (-A) w^2 sin
    else:
        for i in range(N):
            w[W_QD, i] = ref[row, i]
            w[W_VD, i] = ref[row, N + i]
            w[W_AD, i] = ref[row, 2 * N + i]


def run(x0: FloatArray, gains: FloatArray, c_theta: FloatArray, p_payload: FloatArray, lp: FloatArray,
        pp: FloatArray, sine: FloatArray, dscale: float, shared: SharedInputs, rec: FloatArray, met: FloatArray) -> int:
    """Run ``steps`` steps from ``x0 = (q, v, z, x)``; stream the metrics into ``met``, record into ``rec``.

    ``shared`` holds what every point of a batch shares:

    - ``p_theta``: the plant's inertial parameters;
    - ``basis``: a regressor law's base columns among the controller's parameters (empty for the others);
    - ``joint`` ``(J_SIZE, n)``: the sinusoid's phase and offset;
    - the signals: ``ref``, ``(q_d, v_d, a_d)`` per sample ``(steps + 1, 3 n)``, and ``ref_mid`` at the
      midpoints ``(steps, 3 n)`` (RK4), both ignored with ``O_SINUSOID`` (the reference
      ``offset + amp sin(omega t + phase)`` is then evaluated in the loop: a study varies amplitude and
      frequency per point); ``dist``, the disturbance per sample, a joint torque (n) or, with ``O_TOOL_FORCE``,
      a world force (3) at the tool frame, and ``dist_mid`` at the midpoints; ``meas``, the measured
      disturbance per sample ``(steps + 1, n)`` (``O_FEEDFORWARD``); ``tref``, a task-space law's reference
      ``(x_d, v_d, a_d)`` per sample ``(steps + 1, 9)``, and ``tref_mid`` at the midpoints;
    - the scalars (``S_*``): the number of steps; the step [s]; ``1 / eps`` of the friction's
      ``tanh(v / eps)`` [s/rad]; the rejection band [rad]; the first sample that counts as settled; the sample
      from which the plant runs on ``p_payload`` (the step from sample k runs on them when ``k >= k_payload``);
      the control ratio: 0 for a continuous-time controller (``ratio == 0``), else the controller samples
      every ``ratio`` steps, holding ``u`` and advancing ``z`` by forward Euler over its period.

    With ``O_RECORD``, ``rec`` ``(steps + 1, width)`` gets the fields of :data:`lapgrasp.loop.layout.RECORD`,
    at the columns ``R_<FIELD>`` (:func:`lapgrasp.loop.layout.record_layout`): ``q, v, a, u, z, x, d, q_d, v_d,
    a_d, u_ff`` per sample (``d`` the joint torque the plant felt, ``u_ff`` the torque of exact tracking on the
    controller's model, which the feedback energy reads) and, for a task-space law, the tip's position and
    the RCM error (:func:`task_sample`).

    Args:
        x0: Initial ``q`` (n), ``v`` (n), ``z`` (nz) and the plant components' ``x`` (``NX``), concatenated.
        gains: ``(G_SIZE, n)``: K_P, K_D, K_I, K_O, K_B and the effort limits (rows ``G_*``).
        c_theta: The controller's inertial parameters.
        p_payload: The plant's parameters from sample ``k_payload`` on (a grasped payload).
        lp: A law's own parameters (the adaptive law's Gamma and bounds); empty for the other laws.
        pp: The plant components' parameters, slot by slot (``PC<i>_P``).
        sine: ``(2, n)``: the sinusoid's amplitude [rad] and frequency [rad/s] per joint (``O_SINUSOID``).
        dscale: The factor of ``dist``, ``dist_mid`` and ``meas``.
        shared: What the points share (above).
        rec: The records, written with ``O_RECORD``.
        met: The streamed metrics (:data:`MET_SIZE`), written in place.

    Returns:
        The number of samples run: ``steps + 1``, or fewer if the state
        became non-finite or exceeded :data:`DIVERGED_STATE` (checked at every sample).
    """
    w = np.zeros((W_SIZE, N))
    for i in range(N):
        w[W_Q, i] = x0[i]
        w[W_V, i] = x0[N + i]
    zw = np.zeros((Z_SIZE, NZ))
    for i in range(NZ):
        zw[Z_Z, i] = x0[2 * N + i]
        zw[Z_ZR, i] = x0[2 * N + i]
    xw = np.zeros((X_SIZE, NX))
    for i in range(NX):
        xw[X_X, i] = x0[2 * N + NZ + i]
    tref = shared[3][5]
    buffers = (w, zw, xw, np.zeros(3 if shared[5][O_TOOL_FORCE] else N),  # the disturbance at the instant
               np.zeros((N, N)), np.zeros((N, shared[1].shape[0])),  # M(q), the base regressor's columns
               np.zeros(c_theta.shape[0]), np.zeros((6, N)),  # the regressor's parameter vector and work
               np.zeros((max(N_FRAMES, 1), 6, N + 5)),  # the task kinematics (codegen.source.kinematics_layout)
               np.zeros((max(TASK_ROWS, 1), max(N, 9, tref.shape[1]))),  # the task work
               np.zeros((3, N)), np.zeros(TASK_RECORD))  # the tool frame's Jacobian, the measured task
    return integrate(gains, c_theta, p_payload, lp, pp, sine, dscale, shared, rec, met, buffers)


def integrate(  # noqa: C901 - the numba-compiled loop, kept in one piece for speed (every helper inlined)
        gains: FloatArray, c_theta: FloatArray, p_payload: FloatArray, lp: FloatArray, pp: FloatArray,
        sine: FloatArray, dscale: float, shared: SharedInputs, rec: FloatArray, met: FloatArray,
        buffers: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
                       FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]) -> int:
    """The steps of :func:`run` on the state and scratch arrays it allocated (``buffers``: the initial state).

    Nothing here allocates: the compiled back-end compiles this function without numba's reference
    counting and inlines every helper into it, so a step is the arithmetic and the dynamics alone.

    Args:
        gains: ``(G_SIZE, n)``: the gains and the effort limits.
        c_theta: The controller's inertial parameters.
        p_payload: The plant's parameters from sample ``k_payload`` on.
        lp: The law's own parameters.
        pp: The plant components' parameters.
        sine: The sinusoid's amplitude and frequency per joint.
        dscale: The factor of the disturbance.
        shared: What the points share (:func:`run`).
        rec: The records.
        met: The streamed metrics.
        buffers: ``(w, zw, xw, d, M, Y, unit, work, K, tw, J, y)``: the work vectors ``(W_SIZE, n)`` (the state
            ``q, v`` in rows ``W_Q``, ``W_V``), the law's state vectors ``(Z_SIZE, nz)`` (``z`` in row ``Z_Z``),
            the plant components' state vectors ``(X_SIZE, NX)`` (``x`` in row ``X_X``),
            the disturbance at the instant, ``M(q)``, the base regressor's columns, the regressor's parameter
            vector and work, the task kinematics, the task work, the tool frame's Jacobian, the measured task.

    Returns:
        The number of samples run (:func:`run`).
    """
    w, zw, xw, d, M, Y, unit, work, K, tw, J, y = buffers
    p_theta, basis, joint, signals, scalars, opts = shared
    ref, ref_mid, dist, dist_mid, meas, tref, tref_mid = signals
    steps, dt, inv_eps, band, k_settle, k_payload, ratio = scalars
    continuous = ratio == 0
    sinusoid = opts[O_SINUSOID]
    mats = (M, Y, unit, work, K, tw)
    nd = d.shape[0]
    q = w[W_Q]
    v = w[W_V]
    u = w[W_U]
    a = w[W_A]
    z = zw[Z_Z]
    zd = zw[Z_ZD]
    x = xw[X_X]
    xd = xw[X_XD]
    lim = gains[G_LIM]
    for i in range(MET_SIZE):
        met[i] = 0.0
    met[MET_LAST_OUT] = -1.0
    met[MET_DIVERGED] = -1.0
    met[MET_NONFINITE] = -1.0
    met[MET_RCM_MAX] = -1.0
    hc = dt * max(ratio, 1)
    h2 = dt / 2
    h3 = dt / 3
    h6 = dt / 6
    count = 0
    for k in range(steps + 1):
        tk = k * dt
        reference_at(ref, k, sine, joint, tk, w, tref, tw, sinusoid)
        for i in range(nd):
            d[i] = dist[k, i] * dscale
        if opts[O_FEEDFORWARD]:
            for i in range(N):
                w[W_DM, i] = meas[k, i] * dscale
        # one call site per helper: the compiled back-end inlines each site, and every copy costs compile time
        if continuous or k % ratio == 0:
            if SENSE_SLOT >= 0:  # the controller sees what a component senses (motor encoders), not the joints
                measured(q, v, x, pp, w)
            control(c_theta, basis, lp, w[W_QS] if SENSE_SLOT >= 0 else q, w[W_VS] if SENSE_SLOT >= 0 else v, z,
                    gains, inv_eps, w, mats, opts, u, zd)
            if not continuous:
                for i in range(NZ):  # record the z that produced the command being applied
                    zw[Z_ZR, i] = z[i]
                    z[i] += hc * zd[i]
        pt = p_theta if k < k_payload else p_payload  # the plant grasps the payload at sample k_payload
        plant(pt, q, v, x, pp, u, d, opts, J, w[W_DJ], w[W_TAUP], a, xd)
        c_rnea(c_theta, w[W_QD], w[W_VD], w[W_AD], w[W_UFF])  # the torque of exact tracking, for the feedback energy
        metrics_sample(met, k, dt, w[W_QD], q, v, u, w[W_UFF], lim, opts[O_SATURATE] != 0, band, k_settle)
        if USES_TASK:
            task_sample(pt, q, v, K, lp, tref, k, y, met, k_settle)
        if opts[O_RECORD]:
            for i in range(N):
                rec[k, R_Q + i] = q[i]  # the columns: lapgrasp.loop.layout.RECORD, folded per variant
                rec[k, R_V + i] = v[i]
                rec[k, R_A + i] = a[i]
                rec[k, R_U + i] = u[i]
                rec[k, R_D + i] = w[W_DJ, i]
                rec[k, R_Q_REF + i] = w[W_QD, i]
                rec[k, R_V_REF + i] = w[W_VD, i]
                rec[k, R_A_REF + i] = w[W_AD, i]
                rec[k, R_U_FF + i] = w[W_UFF, i]
            for i in range(NZ):
                rec[k, R_Z + i] = z[i] if continuous else zw[Z_ZR, i]
            for i in range(NX):
                rec[k, R_X + i] = x[i]
            if USES_TASK:
                for i in range(3):
                    rec[k, R_TIP + i] = y[i]
                rec[k, R_RCM_ERROR] = y[3]
        count = k + 1
        total = 0.0  # every sample, the last one too: a run that blows up in its last steps is caught
        for i in range(N):
            total += abs(q[i]) + abs(v[i])
        for i in range(NX):
            total += abs(x[i])
        if not total < DIVERGED_STATE:  # non-finite, or beyond anything physical
            if met[MET_DIVERGED] < 0:
                met[MET_DIVERGED] = k
            break
        if k == steps:
            break
        if opts[O_INTEGRATOR] == EULER:
            for i in range(N):
                v[i] += dt * a[i]
                q[i] += dt * v[i]
            if continuous:
                for i in range(NZ):
                    z[i] += dt * zd[i]
            for i in range(NX):  # the components' state: forward Euler, at the rate of the step's start
                x[i] += dt * xd[i]
            continue
        # classical RK4: stage s uses the previous stage's rates
        for s in range(3):
            step = dt if s == 2 else h2
            for i in range(N):
                w[W_SQ + s, i] = q[i] + step * (v[i] if s == 0 else w[W_SV + s - 1, i])
                w[W_SV + s, i] = v[i] + step * (a[i] if s == 0 else w[W_SA + s - 1, i])
            end = s == 2  # the last stage is at the step's end, the others at its midpoint
            row = k + 1 if end else k
            reference_at(ref if end else ref_mid, row, sine, joint, (k + 1) * dt if end else tk + h2, w,
                         tref if end else tref_mid, tw, sinusoid)
            stage_dist = dist if end else dist_mid
            for i in range(nd):
                d[i] = stage_dist[row, i] * dscale
            for i in range(NX):
                xw[X_SX + s, i] = x[i] + step * (xd[i] if s == 0 else xw[X_SXD + s - 1, i])
            if continuous:
                for i in range(NZ):
                    zw[Z_SZ + s, i] = z[i] + step * (zd[i] if s == 0 else zw[Z_SZD + s - 1, i])
                if SENSE_SLOT >= 0:
                    measured(w[W_SQ + s], w[W_SV + s], xw[X_SX + s], pp, w)
                control(c_theta, basis, lp, w[W_QS] if SENSE_SLOT >= 0 else w[W_SQ + s],
                        w[W_VS] if SENSE_SLOT >= 0 else w[W_SV + s], zw[Z_SZ + s], gains, inv_eps, w, mats,
                        opts, w[W_SU], zw[Z_SZDOT])
                for i in range(NZ):
                    zw[Z_SZD + s, i] = zw[Z_SZDOT, i]
            else:
                for i in range(N):  # a sampled controller's command is held over the step
                    w[W_SU, i] = u[i]
            plant(pt, w[W_SQ + s], w[W_SV + s], xw[X_SX + s], pp, w[W_SU], d, opts, J, w[W_SDJ], w[W_TAUP],
                  w[W_SACC], xw[X_SXDOT])
            for i in range(N):
                w[W_SA + s, i] = w[W_SACC, i]
            for i in range(NX):
                xw[X_SXD + s, i] = xw[X_SXDOT, i]
        for i in range(N):
            q[i] += h6 * (v[i] + w[W_SV + 2, i]) + h3 * (w[W_SV, i] + w[W_SV + 1, i])
            v[i] += h6 * (a[i] + w[W_SA + 2, i]) + h3 * (w[W_SA, i] + w[W_SA + 1, i])
        if continuous:
            for i in range(NZ):
                z[i] += h6 * (zd[i] + zw[Z_SZD + 2, i]) + h3 * (zw[Z_SZD, i] + zw[Z_SZD + 1, i])
        for i in range(NX):
            x[i] += h6 * (xd[i] + xw[X_SXD + 2, i]) + h3 * (xw[X_SXD, i] + xw[X_SXD + 1, i])
    return count


def run_batch(x0: FloatArray, gains: FloatArray, c_theta: FloatArray, p_payload: FloatArray, lp: FloatArray,
              pp: FloatArray, sine: FloatArray, dscale: FloatArray, shared: SharedInputs, rec: FloatArray,
              met: FloatArray, counts: IntArray) -> None:
    """:func:`run` for N points at once, one parallel region: row ``j`` of every argument but ``shared`` is point j.

    Each point's arithmetic is that of a single :func:`run`, whatever N.

    Args:
        x0: Per point: the initial ``(q, v, z, x)``, ``(N, 2 n + nz + NX)``.
        gains: Per point: the gains and effort limits, ``(N, G_SIZE, n)``.
        c_theta: Per point: the controller's inertial parameters, ``(N, parameters)``.
        p_payload: Per point: the plant's parameters once it holds a payload, ``(N, parameters)``.
        lp: Per point: the law's own parameters, ``(N, law parameters)``.
        pp: Per point: the plant components' parameters, ``(N, component parameters)``.
        sine: Per point: the sinusoid's amplitude [rad] and frequency [rad/s], ``(N, 2, n)``.
        dscale: Per point: the factor of the disturbance, ``(N,)``.
        shared: What the points share (:func:`run`).
        rec: Per point: the records, ``(N, steps + 1, width)`` (``(N, 1, width)`` unless ``O_RECORD``).
        met: Per point: the streamed metrics, ``(N, MET_SIZE)``.
        counts: Written per point: the number of samples run, ``(N,)``.
    """
    # numba's parallel region takes arrays and scalars, not tuples of them: shared is taken apart out of it
    p_theta, basis, joint, signals, scalars, opts = shared
    ref, ref_mid, dist, dist_mid, meas, tref, tref_mid = signals
    steps, dt, inv_eps, band, k_settle, k_payload, ratio = scalars
    integrator, saturate, anti_windup, feedforward, tool_force, sinusoid, record = opts
    for j in prange(x0.shape[0]):  # numba's prange, or range on the reference back-end
        point_shared = (p_theta, basis, joint, (ref, ref_mid, dist, dist_mid, meas, tref, tref_mid),
                        (steps, dt, inv_eps, band, k_settle, k_payload, ratio),
                        (integrator, saturate, anti_windup, feedforward, tool_force, sinusoid, record))
        counts[j] = run(x0[j], gains[j], c_theta[j], p_payload[j], lp[j], pp[j], sine[j], dscale[j], point_shared,
                        rec[j], met[j])
