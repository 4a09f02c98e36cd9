"""Computed torque with PD that cancels a momentum observer's disturbance estimate.

``u = rnea(q, v, a_d + K_D e' + K_P e) - r``, ``r = K_O (M(q) v - w)``,
``w' = u + C(q, v)^T v - g(q) + r`` (De Luca and Mattone 2003): on an exact
model ``r' = K_O (d - r)``. The rate reads the command as applied (after
saturation), so the estimate stays right while saturated.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from . import pd

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = True
USES_REGRESSOR = False
USES_TASK = False

#: The PD reference acceleration a_d + K_D e' + K_P e [rad/s^2], as computed torque with PD.
acceleration = pd.acceleration


def command(tau, z, ko, p, v, v_ref, kd, Y, u):
    """``tau - r`` with ``r = K_O (p - w)`` [N m]."""
    for i in range(tau.shape[0]):
        u[i] = tau[i] - ko[i] * (p[i] - z[i])


def rate(u, q, v, z, qd, ki, ko, M, p, ctv, g, Y, v_ref, lp, tw, zdot):
    """``w' = u + C^T v - g + r`` [N m]."""
    for i in range(q.shape[0]):
        zdot[i] = u[i] + ctv[i] - g[i] + ko[i] * (p[i] - z[i])
