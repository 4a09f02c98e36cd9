"""Adaptive computed torque (Slotine and Li 1987) on the base regressor, with an optional integral.

With ``e = q_d - q``, the sliding variable ``s = e' + Lambda e``, the reference
velocity ``v_r = v_d + Lambda e`` and acceleration ``a_r = a_d + Lambda e'``:

- ``u = Y_b(q, v, v_r, a_r) theta_b + K_D s + tau_I``,
- ``theta_b' = Gamma Y_b^T s`` (``Gamma`` symmetric positive definite); a component at a bound of
  the box ``[lo, hi]`` stops moving outwards (it may pass the bound by one step's rate),
- ``tau_I' = K_I s`` (``K_I = 0``: Slotine-Li alone).

``Y_b`` is the regressor of ``M(q) a_r + C(q, v) v_r + g(q)`` in the base
parameters (:mod:`lapgrasp.parameters`). With ``V = s^T M s / 2 +
theta~^T Gamma^-1 theta~ / 2 + (tau_I + d)^T K_I^-1 (tau_I + d) / 2`` and
``M' = C + C^T``, ``V' = -s^T (K_D + D) s`` under a constant torque ``d`` (``D`` the
joints' viscous damping, when the base parameters hold it): ``s``, and
so ``e``, go to zero; the estimate reaches the truth when the reference
excites every base parameter. With a diagonal ``Gamma`` the projection (zero
rate at a bound, outwards) keeps ``V' <= -s^T K_D s`` while the truth lies
inside the box; with a full ``Gamma`` it only bounds the estimate (the proof
would need the projection in ``Gamma``'s metric).

With an integral (``K_I > 0``) under a constant ``d``, ``tau_I`` converges to
``-d`` and ``theta_b`` to the truth when ``[Y_b, I]`` is exciting; a reference
along which some regressor column is nearly constant separates them slowly.

The loop's gain arrays carry ``Lambda`` [1/s] (``kp``), ``K_D`` [N m s/rad]
(``kd``) and ``K_I`` [N m/rad] (``ki``); ``lp`` holds ``Gamma`` (``p_b x p_b``,
row by row), then ``lo`` and ``hi`` (``p_b`` each); ``z`` is ``theta_b`` (``p_b``)
then ``tau_I`` (n).
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .._typing import FloatArray

NZ = "base+nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = True
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray,
                 kp: FloatArray, kd: FloatArray, ki: FloatArray, lp: FloatArray, K: FloatArray, tw: FloatArray,
                 a_ref: FloatArray, v_ref: FloatArray) -> None:
    """``a_r = a_d + Lambda e'`` [rad/s^2]; ``v_r = v_d + Lambda e`` [rad/s].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        qd: Reference position [rad].
        vd: Reference velocity [rad/s].
        ad: Reference acceleration [rad/s^2].
        kp: ``Lambda`` per joint [1/s].
        a_ref: Written: ``a_r`` [rad/s^2].
        v_ref: Written: ``v_r`` [rad/s].
    """
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kp[i] * (vd[i] - v[i])
        v_ref[i] = vd[i] + kp[i] * (qd[i] - q[i])


def command(tau: FloatArray, z: FloatArray, ko: FloatArray, p: FloatArray, v: FloatArray, v_ref: FloatArray,
            kd: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``Y_b theta_b + K_D s + tau_I`` [N m], ``s = v_r - v``.

    Args:
        z: ``theta_b`` (``p_b``), then ``tau_I`` (n).
        v: Velocity [rad/s].
        v_ref: The reference velocity ``v_r`` [rad/s].
        kd: ``K_D`` per joint [N m s/rad].
        Y: The base regressor ``Y_b(q, v, v_r, a_r)``, ``(n, p_b)``.
        u: Written: the command before saturation [N m].
    """
    n = v.shape[0]
    nb = Y.shape[1]
    for i in range(n):
        x = kd[i] * (v_ref[i] - v[i]) + z[nb + i]
        for b in range(nb):
            x += Y[i, b] * z[b]
        u[i] = x


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, qd: FloatArray, ki: FloatArray, ko: FloatArray,
         M: FloatArray, p: FloatArray, ctv: FloatArray, g: FloatArray, Y: FloatArray, v_ref: FloatArray, lp: FloatArray,
         tw: FloatArray, zdot: FloatArray) -> None:
    """``theta_b' = Gamma Y_b^T s`` (projected on ``[lo, hi]``), ``tau_I' = K_I s``.

    Args:
        v: Velocity [rad/s].
        z: ``theta_b`` (``p_b``), then ``tau_I`` (n).
        ki: ``K_I`` per joint [N m/rad].
        Y: The base regressor ``Y_b(q, v, v_r, a_r)``, ``(n, p_b)``.
        v_ref: The reference velocity ``v_r`` [rad/s].
        lp: ``Gamma`` (``p_b x p_b``, row by row), then ``lo`` and ``hi`` (``p_b`` each).
        zdot: Written: the rate of ``z``.
    """
    n = v.shape[0]
    nb = Y.shape[1]
    off = nb * nb
    for b in range(nb):
        x = 0.0
        for c in range(nb):
            yts = 0.0  # (Y^T s)_c
            for i in range(n):
                yts += Y[i, c] * (v_ref[i] - v[i])
            x += lp[b * nb + c] * yts
        if (z[b] >= lp[off + nb + b] and x > 0) or (z[b] <= lp[off + b] and x < 0):
            x = 0.0
        zdot[b] = x
    for i in range(n):
        zdot[nb + i] = ki[i] * (v_ref[i] - v[i])
