"""Computed torque with integral action in torque space.

``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``:
``tau_I`` settles at ``-d`` for a constant ``d`` whatever ``M(q)`` does.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import pd
from .base import INTEGRAL_KEYS, MODEL_KEYS, OPTION_KEYS, PD_KEYS, Controller

if TYPE_CHECKING:
    from .._typing import FloatArray

NZ = "nv"
USES_MASS = True
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False

#: The PD reference acceleration a_d + K_D e' + K_P e [rad/s^2], as computed torque with PD.
acceleration = pd.acceleration


def command(tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray, v_ref: FloatArray,
            kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``tau + tau_I`` [N m].

    Args:
        tau: ``rnea(q, v, a_ref)`` [N m].
        z: The integral torque ``tau_I`` [N m].
        u: Written: the command before saturation [N m].
    """
    for i in range(tau.shape[0]):
        u[i] = tau[i] + z[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, ki: FloatArray, ko: FloatArray,
         M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray, Y: FloatArray, v_ref: FloatArray, lp: FloatArray,
         tw: FloatArray, zdot: FloatArray) -> None:
    """``tau_I' = M(q) K_I (q_d - q)`` [N m/s].

    Args:
        q: Position [rad].
        qd: Reference position [rad].
        ki: ``K_I`` per joint [1/s^3].
        M: ``M(q)`` (``USES_MASS``).
        zdot: Written: the rate of ``z``.
    """
    n = q.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * (ki[j] * (qd[j] - q[j]))
        zdot[i] = s


def torque_per_state(ki: FloatArray, mass_diagonal: FloatArray) -> FloatArray:
    """Torque [N m] one unit of ``z`` commands, per joint: 1, ``z`` is a torque (back-calculation's scale).

    Args:
        ki: ``K_I`` per joint [1/s^3].
        mass_diagonal: ``M_jj(q)`` per joint [kg m^2]; unused here (the state is a torque already).
    """
    return 1.0 + 0.0 * ki


class ComputedTorqueTorqueIntegral(Controller):
    """Computed torque with integral action in torque space.

    ``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``:
    ``tau_I`` settles at ``-d`` for a constant ``d`` whatever ``M(q)`` does.

    Args: as :class:`Controller`; the gains are validated by Routh-Hurwitz.
    """

    TOML_TYPE = "computed-torque-torque-integral"
    EXAMPLE = ("paper-fig8", {"type": "computed-torque-torque-integral"}, 1.0)
    KEYS = PD_KEYS | INTEGRAL_KEYS | OPTION_KEYS | MODEL_KEYS
    name = "computed torque + integral, torque level"
    integral = True
