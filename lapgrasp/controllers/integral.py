"""Computed torque with integral action in acceleration space, the paper's eq. (7)-(8).

``a_ref = a_d + K_D e' + K_P e + K_I z``, ``z' = e = q_d - q``, ``u = rnea(q, v, a_ref)``.
Under a constant torque ``d`` the integral settles at ``M(q)^-1 d``: constant
only where ``M`` is (see the package docstring of :mod:`lapgrasp.controllers`).
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..loop.core import G_KD, G_KI, G_KP, W_AD, W_AREF, W_QD, W_TAU, W_VD
from .base import INTEGRAL_KEYS, MODEL_KEYS, OPTION_KEYS, PD_KEYS, Controller

if TYPE_CHECKING:
    from .._typing import FloatArray

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, lp: FloatArray,
                 K: FloatArray, tw: FloatArray) -> None:
    """``a_d + K_D e' + K_P e + K_I z`` [rad/s^2].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]), ``w[W_VD]`` (Reference velocity [rad/s]), ``w[W_AD]`` (Reference
            acceleration [rad/s^2]), ``w[W_AREF]`` (Written: the reference acceleration [rad/s^2]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KP]`` (``K_P`` per joint [1/s^2]), ``gains[G_KD]`` (``K_D`` per joint [1/s]), ``gains[G_KI]``
            (``K_I`` per joint [1/s^3]).
        q: Position [rad].
        v: Velocity [rad/s].
        z: The integral of the error ``q_d - q`` [rad s].
    """
    qd = w[W_QD]
    vd = w[W_VD]
    ad = w[W_AD]
    kp = gains[G_KP]
    kd = gains[G_KD]
    ki = gains[G_KI]
    a_ref = w[W_AREF]
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i]) + ki[i] * z[i]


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
    """``z' = q_d - q`` [rad].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        q: Position [rad].
        zdot: Written: the rate of ``z``.
    """
    qd = w[W_QD]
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
