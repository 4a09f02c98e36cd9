"""Computed torque with integral action in torque space.

``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``:
``tau_I`` settles at ``-d`` for a constant ``d`` whatever ``M(q)`` does.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..loop.core import G_KI, W_QD, W_TAU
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


def command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``tau + tau_I`` [N m].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_TAU]`` (``rnea(q, v, a_ref)`` [N m]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        z: The integral torque ``tau_I`` [N m].
        u: Written: the command before saturation [N m].
    """
    tau = w[W_TAU]
    for i in range(tau.shape[0]):
        u[i] = tau[i] + z[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """``tau_I' = M(q) K_I (q_d - q)`` [N m/s].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KI]`` (``K_I`` per joint [1/s^3]).
        q: Position [rad].
        M: ``M(q)`` (``USES_MASS``).
        zdot: Written: the rate of ``z``.
    """
    qd = w[W_QD]
    ki = gains[G_KI]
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
