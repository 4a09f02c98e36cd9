"""Computed torque with integral action in acceleration space, the paper's eq. (7)-(8).

``a_ref = a_d + K_D e' + K_P e + K_I z``, ``z' = e = q_d - q``, ``u = rnea(q, v, a_ref)``.
Under a constant torque ``d`` the integral settles at ``M(q)^-1 d``: constant
only where ``M`` is (see the package docstring of :mod:`lapgrasp.controllers`).
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import INTEGRAL_KEYS, MODEL_KEYS, OPTION_KEYS, PD_KEYS, Controller

if TYPE_CHECKING:
    from .._typing import FloatArray

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray,
                 kp: FloatArray, kd: FloatArray, ki: FloatArray, lp: FloatArray, K: FloatArray, tw: FloatArray,
                 a_ref: FloatArray, v_ref: FloatArray) -> None:
    """``a_d + K_D e' + K_P e + K_I z`` [rad/s^2].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        z: The integral of the error ``q_d - q`` [rad s].
        qd: Reference position [rad].
        vd: Reference velocity [rad/s].
        ad: Reference acceleration [rad/s^2].
        kp: ``K_P`` per joint [1/s^2].
        kd: ``K_D`` per joint [1/s].
        ki: ``K_I`` per joint [1/s^3].
        a_ref: Written: the reference acceleration [rad/s^2].
    """
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i]) + ki[i] * z[i]


def command(tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray, v_ref: FloatArray,
            kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """RNEA's torque [N m].

    Args:
        tau: ``rnea(q, v, a_ref)`` [N m].
        u: Written: the command before saturation [N m].
    """
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, ki: FloatArray, ko: FloatArray,
         M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray, Y: FloatArray, v_ref: FloatArray, lp: FloatArray,
         tw: FloatArray, zdot: FloatArray) -> None:
    """``z' = q_d - q`` [rad].

    Args:
        q: Position [rad].
        qd: Reference position [rad].
        zdot: Written: the rate of ``z``.
    """
    for i in range(q.shape[0]):
        zdot[i] = qd[i] - q[i]


def torque_per_state(ki: FloatArray, mass_diagonal: FloatArray) -> FloatArray:
    """Torque [N m] one unit of ``z`` commands, per joint: ``k_i M_jj(q)`` (back-calculation's scale).

    Args:
        ki: ``K_I`` per joint [1/s^3].
        mass_diagonal: ``M_jj(q)`` per joint [kg m^2].
    """
    return ki * mass_diagonal


class ComputedTorqueIntegral(Controller):
    """Computed torque with integral action in acceleration space, eq. (7)-(8).

    ``a_ref = a_d + K_D e' + K_P e + K_I z``, ``z' = e``, ``u = rnea(q, v, a_ref)``.

    Args: as :class:`Controller`; the gains are validated by Routh-Hurwitz.
    """

    TOML_TYPE = "computed-torque-integral"
    EXAMPLE = ("paper-fig8", {}, 1.0)
    KEYS = PD_KEYS | INTEGRAL_KEYS | OPTION_KEYS | MODEL_KEYS
    name = "computed torque + integral, acceleration level (eq. 7-8)"
    integral = True
