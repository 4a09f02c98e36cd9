"""Computed torque with PD that cancels a momentum observer's disturbance estimate.

``u = rnea(q, v, a_d + K_D e' + K_P e) - r``, ``r = K_O (M(q) v - w)``,
``w' = u + C(q, v)^T v - g(q) + r`` (De Luca and Mattone 2003): on an exact
model ``r' = K_O (d - r)``. The rate reads the command as applied (after
saturation), so the estimate stays right while saturated.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import pd

if TYPE_CHECKING:
    from .._typing import FloatArray

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = True
USES_REGRESSOR = False
USES_TASK = False

#: The PD reference acceleration a_d + K_D e' + K_P e [rad/s^2], as computed torque with PD.
acceleration = pd.acceleration


def command(tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray, v_ref: FloatArray,
            kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``tau - r`` with ``r = K_O (p - w)`` [N m].

    Args:
        tau: ``rnea(q, v, a_ref)`` [N m].
        z: The observer state ``w`` [N m s].
        ko: ``K_O`` per joint [1/s].
        p: ``p = M(q) v`` [N m s] (``USES_MOMENTUM``).
        u: Written: the command before saturation [N m].
    """
    for i in range(tau.shape[0]):
        u[i] = tau[i] - ko[i] * (p[i] - z[i])


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, ki: FloatArray, ko: FloatArray,
         M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray, Y: FloatArray, v_ref: FloatArray, lp: FloatArray,
         tw: FloatArray, zdot: FloatArray) -> None:
    """``w' = u + C^T v - g + r`` [N m].

    Args:
        u: The command as applied, after saturation [N m].
        q: Position [rad].
        z: The observer state ``w`` [N m s].
        ko: ``K_O`` per joint [1/s].
        p: ``p = M(q) v`` [N m s] (``USES_MOMENTUM``).
        ctv: ``C(q, v)^T v`` [N m] (``USES_MOMENTUM``).
        g: ``g(q)`` [N m] (``USES_MOMENTUM``).
        zdot: Written: the rate of ``z``.
    """
    for i in range(q.shape[0]):
        zdot[i] = u[i] + ctv[i] - g[i] + ko[i] * (p[i] - z[i])
