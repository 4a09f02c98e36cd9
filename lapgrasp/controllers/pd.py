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
package hands every file here to the loop (:func:`lapgrasp.loop.register_laws`, :data:`lapgrasp.loop.LAWS`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import Controller

if TYPE_CHECKING:
    from .._typing import FloatArray

#: Size of the internal state z: 0, "nv" (one per joint), or "base+nv" (base parameters, then one per joint).
NZ = 0
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray,
                 kp: FloatArray, kd: FloatArray, ki: FloatArray, lp: FloatArray, K: FloatArray, tw: FloatArray,
                 a_ref: FloatArray, v_ref: FloatArray) -> None:
    """The reference acceleration passed to RNEA [rad/s^2].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        z: The law's internal state; unused here.
        qd: Reference position [rad].
        vd: Reference velocity [rad/s].
        ad: Reference acceleration [rad/s^2].
        kp: ``K_P`` per joint [1/s^2].
        kd: ``K_D`` per joint [1/s].
        ki: ``K_I`` per joint [1/s^3]; unused here.
        lp: A regressor or task-space law's own parameters; unused here.
        K: A task-space law's task kinematics; unused here.
        tw: A task-space law's task work (row 0: the task reference); unused here.
        a_ref: Written: the reference acceleration [rad/s^2].
        v_ref: Written by a regressor law: the reference velocity [rad/s]; unused here.
    """
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kd[i] * (vd[i] - v[i]) + kp[i] * (qd[i] - q[i])


def command(tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray, v_ref: FloatArray,
            kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """The command before saturation [N m]: here RNEA's torque itself.

    Args:
        tau: ``rnea(q, v, a_ref)`` [N m].
        z: The law's internal state; unused here.
        ko: ``K_O`` per joint [1/s]; unused here.
        p: ``p = M(q) v`` [N m s] (``USES_MOMENTUM``); unused here.
        v: Velocity [rad/s]; unused here.
        v_ref: A regressor law's reference velocity [rad/s]; unused here.
        kd: ``K_D`` per joint [1/s]; unused here.
        Y: A regressor law's base regressor ``Y_b(q, v, v_ref, a_ref)``, ``(n, p_b)``; unused here.
        u: Written: the command before saturation [N m].
    """
    for i in range(tau.shape[0]):
        u[i] = tau[i]


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, ki: FloatArray, ko: FloatArray,
         M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray, Y: FloatArray, v_ref: FloatArray, lp: FloatArray,
         tw: FloatArray, zdot: FloatArray) -> None:
    """The rate of the internal state (none for PD).

    Args:
        u: The command as applied, after saturation [N m]; unused here.
        q: Position [rad]; unused here.
        v: Velocity [rad/s]; unused here.
        z: The law's internal state (none for PD).
        qd: Reference position [rad]; unused here.
        ki: ``K_I`` per joint [1/s^3]; unused here.
        ko: ``K_O`` per joint [1/s]; unused here.
        M: ``M(q)`` (``USES_MASS``); unused here.
        p: ``p = M(q) v`` [N m s] (``USES_MOMENTUM``); unused here.
        ctv: ``C(q, v)^T v`` [N m] (``USES_MOMENTUM``); unused here.
        g: ``g(q)`` [N m] (``USES_MOMENTUM``); unused here.
        Y: A regressor law's base regressor ``Y_b(q, v, v_ref, a_ref)``, ``(n, p_b)``; unused here.
        v_ref: A regressor law's reference velocity [rad/s]; unused here.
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
