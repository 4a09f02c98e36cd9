"""Computed torque with integral action in torque space.

``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``:
``tau_I`` settles at ``-d`` for a constant ``d`` whatever ``M(q)`` does.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from . import pd

NZ = "nv"
USES_MASS = True
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False

#: The PD reference acceleration a_d + K_D e' + K_P e [rad/s^2], as computed torque with PD.
acceleration = pd.acceleration


def command(tau, z, ko, p, v, v_ref, kd, Y, u):
    """``tau + tau_I`` [N m]."""
    for i in range(tau.shape[0]):
        u[i] = tau[i] + z[i]


def rate(u, q, v, z, qd, ki, ko, M, p, ctv, g, Y, v_ref, lp, tw, zdot):
    """``tau_I' = M(q) K_I (q_d - q)`` [N m/s]."""
    n = q.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * (ki[j] * (qd[j] - q[j]))
        zdot[i] = s


def torque_per_state(ki, mass_diagonal):
    """Torque [N m] one unit of ``z`` commands, per joint: 1, ``z`` is a torque (back-calculation's scale)."""
    return 1.0 + 0.0 * ki
