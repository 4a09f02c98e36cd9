"""Computed torque with PD, the paper's eq. (13).

``a_ref = a_d + K_D (v_d - v) + K_P (q_d - q)``, ``u = rnea(q, v, a_ref)``.

A law file holds the law's class (:class:`ComputedTorque` here) and its arithmetic: plain Python that
numba's nopython mode compiles and that the reference back-end runs as it is (:mod:`lapgrasp.loop`).
The arithmetic takes its inputs grouped: the state ``q, v, z``, the loop's work vectors ``w``
``(W_SIZE, n)`` and the gains ``(G_SIZE, n)``, each read by its rows (``W_*``, ``G_*`` of
:mod:`lapgrasp.loop.core`: the reference ``w[W_QD]``, ``w[W_VD]``, ``w[W_AD]``, the gains
``gains[G_KP]`` ...). ``acceleration`` writes ``w[W_AREF]``; the loop computes
``w[W_TAU] = rnea(q, v, a_ref)`` and, when the law asks, ``M(q)`` (``USES_MASS``) and the momentum
terms ``w[W_P] = M(q) v``, ``w[W_CTV] = C(q, v)^T v`` and ``w[W_G] = g(q)`` (``USES_MOMENTUM``);
``command`` writes the command before saturation into its last argument, and ``rate`` the rate of ``z``;
the loop saturates the command and applies anti-windup to the rate.

A regressor law (``USES_REGRESSOR``, :mod:`lapgrasp.controllers.adaptive`) also writes the reference
velocity ``w[W_VREF]`` in ``acceleration``; the loop then gives it, instead of ``tau``, the base
regressor ``Y = Y_b(q, v, v_ref, a_ref)`` (``n x p_b``) and the law's parameters ``lp``.

A task-space law (``USES_TASK``, :mod:`lapgrasp.controllers.task_space`) reads ``K``, the kinematics of
its task frames, and ``tw``, the task work whose row 0 holds the task reference ``(x_d, v_d, a_d)`` at
this instant. It also gives ``output(K, lp, y)``, the task it measures (the tip's position and the RCM
error) from the plant's kinematics at a sample, which the loop streams into its task metrics and records.

A law with an internal state that anti-windup may act on (an integral, first in ``z``) also gives
``torque_per_state(ki, mass_diagonal)``, the torque one unit of ``z`` commands, which scales
back-calculation (plain Python, not compiled).

To add a law: one new file here with this interface and its class (ARCHITECTURE.md, "To add"):
:mod:`lapgrasp.controllers.registry` finds it and hands it to the loop.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..loop.core import G_KD, G_KP, W_AD, W_AREF, W_QD, W_TAU, W_VD
from .base import Controller

if TYPE_CHECKING:
    from .._typing import FloatArray

#: Size of the internal state z, for the reader: 0, "nv" (one per joint), "2nv", or "base+nv" (base parameters,
#: then one per joint); the class's ``_state_size`` gives the number.
NZ = 0
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, lp: FloatArray,
                 K: FloatArray, tw: FloatArray) -> None:
    """The reference acceleration passed to RNEA [rad/s^2].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]), ``w[W_VD]`` (Reference velocity [rad/s]), ``w[W_AD]`` (Reference
            acceleration [rad/s^2]), ``w[W_AREF]`` (Written: the reference acceleration [rad/s^2]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KP]`` (``K_P`` per joint [1/s^2]), ``gains[G_KD]`` (``K_D`` per joint [1/s]).
        q: Position [rad].
        v: Velocity [rad/s].
        z: The law's internal state; unused here.
        lp: A regressor or task-space law's own parameters; unused here.
        K: A task-space law's task kinematics; unused here.
        tw: A task-space law's task work (row 0: the task reference); unused here.
    """
    qd = w[W_QD]
    vd = w[W_VD]
    ad = w[W_AD]
    kp = gains[G_KP]
    kd = gains[G_KD]
    a_ref = w[W_AREF]
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i])


def command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """The command before saturation [N m]: here RNEA's torque itself.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_TAU]`` (``rnea(q, v, a_ref)`` [N m]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        z: The law's internal state; unused here.
        v: Velocity [rad/s]; unused here.
        Y: A regressor law's base regressor ``Y_b(q, v, v_ref, a_ref)``, ``(n, p_b)``; unused here.
        u: Written: the command before saturation [N m].
    """
    tau = w[W_TAU]
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """The rate of the internal state (none for PD).

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        u: The command as applied, after saturation [N m]; unused here.
        q: Position [rad]; unused here.
        v: Velocity [rad/s]; unused here.
        z: The law's internal state (none for PD).
        M: ``M(q)`` (``USES_MASS``); unused here.
        Y: A regressor law's base regressor ``Y_b(q, v, v_ref, a_ref)``, ``(n, p_b)``; unused here.
        lp: A regressor or task-space law's own parameters; unused here.
        tw: A task-space law's task work (row 0: the task reference); unused here.
        zdot: Written: the rate of ``z`` (none for PD).
    """


class ComputedTorque(Controller):
    """Computed torque with PD, the paper's eq. (13).

    ``u = M(q) (a_d + K_D (v_d - v) + K_P (q_d - q)) + C(q, v) v + g(q)``.

    Args: as :class:`Controller`; ``gains.ki`` must be zero.
    """

    TOML_TYPE = "computed-torque"
    EXAMPLE = ("paper-pd-disturbed", {}, 1.0)
    name = "computed torque, PD (eq. 13)"
    integral = False
