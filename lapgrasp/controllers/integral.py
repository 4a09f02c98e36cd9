"""Computed torque with integral action in acceleration space, the paper's eq. (7)-(8).

``a_ref = a_d + K_D e' + K_P e + K_I z``, ``z' = e = q_d - q``, ``u = rnea(q, v, a_ref)``.
Under a constant torque ``d`` the integral settles at ``M(q)^-1 d``: constant
only where ``M`` is (see the package docstring of :mod:`lapgrasp.controllers`).
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q, v, z, qd, vd, ad, kp, kd, ki, lp, K, tw, a_ref, v_ref):
    """``a_d + K_D e' + K_P e + K_I z`` [rad/s^2]."""
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i]) + ki[i] * z[i]


def command(tau, z, ko, p, v, v_ref, kd, Y, u):
    """RNEA's torque [N m]."""
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u, q, v, z, qd, ki, ko, M, p, ctv, g, Y, v_ref, lp, tw, zdot):
    """``z' = q_d - q`` [rad]."""
    for i in range(q.shape[0]):
        zdot[i] = qd[i] - q[i]


def torque_per_state(ki, mass_diagonal):
    """Torque [N m] one unit of ``z`` commands, per joint: ``k_i M_jj(q)`` (back-calculation's scale)."""
    return ki * mass_diagonal
