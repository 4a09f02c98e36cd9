"""Computed torque with PD, the paper's eq. (13).

``a_ref = a_d + K_D (v_d - v) + K_P (q_d - q)``, ``u = rnea(q, v, a_ref)``.

A law file holds the law's arithmetic and nothing else, as plain Python that
numba's nopython mode compiles and that the reference back-end runs as it is
(:mod:`lapgrasp.loop`). The loop computes ``tau = rnea(q, v, a_ref)`` and, when
the law asks, ``M(q)`` (``USES_MASS``) and the momentum terms ``p = M(q) v``,
``C(q, v)^T v`` and ``g(q)`` (``USES_MOMENTUM``); it saturates the command and
applies anti-windup to the rate. Every function writes into its last argument.

A regressor law (``USES_REGRESSOR``, :mod:`lapgrasp.controllers.adaptive`)
also writes the reference velocity ``v_ref`` in ``acceleration``; the loop then
gives it, instead of ``tau``, the base regressor ``Y = Y_b(q, v, v_ref, a_ref)``
(``n x p_b``) and the law's parameters ``lp``. The other laws ignore ``v_ref``,
``Y`` and ``lp``.

A task-space law (``USES_TASK``, :mod:`lapgrasp.controllers.task_space`) reads
``K``, the kinematics of its task frames, and ``tw``, the task work whose row 0
holds the task reference ``(x_d, v_d, a_d)`` at this instant; the other laws
ignore both. It also gives ``output(K, lp, y)``, the task it measures (the tip's
position and the RCM error) from the plant's kinematics at a sample, which the
loop streams into its task metrics and records.

A law with an internal state that anti-windup may act on (``NZ = "nv"`` and an
integral) also gives ``torque_per_state(ki, mass_diagonal)``, the torque one
unit of ``z`` commands, which scales back-calculation (plain Python, not compiled).

To add a law: a new file here with this interface, a class in
:mod:`lapgrasp.controllers` that names it (``law_file``), and its test; the
loop finds the file by itself (:data:`lapgrasp.loop.LAWS`).
"""

#: Size of the internal state z: 0, "nv" (one per joint), or "base+nv" (base parameters, then one per joint).
NZ = 0
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q, v, z, qd, vd, ad, kp, kd, ki, lp, K, tw, a_ref, v_ref):
    """The reference acceleration passed to RNEA [rad/s^2]."""
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i])


def command(tau, z, ko, p, v, v_ref, kd, Y, u):
    """The command before saturation [N m]: here RNEA's torque itself."""
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u, q, v, z, qd, ki, ko, M, p, ctv, g, Y, v_ref, lp, tw, zdot):
    """The rate of the internal state (none for PD)."""
