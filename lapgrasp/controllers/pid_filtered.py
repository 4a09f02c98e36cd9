"""Computed torque with PID whose derivative is filtered: no velocity in the feedback.

With ``e = q_d - q``, the derivative term is the error's rate through a first-order
filter of time constant ``T_f``, ``D = s / (T_f s + 1) e``, realised as
``D = (e - w) / T_f``, ``w' = D`` (``w`` follows ``e`` with lag ``T_f``):

- ``a_ref = a_d + K_P e + K_D D + K_I z``, ``z' = e``, ``u = rnea(q, v, a_ref)``;
- the law's state is ``z`` (n), then ``w`` (n), both zero at the start: a run that starts off its
  reference sees the filtered derivative kick, ``D(0) = e(0) / T_f``, as a real filter would.

On an exact model ``e'' = -(K_P e + K_D D + K_I z)``, per joint the quartic
``T_f s^4 + s^3 + (K_D + K_P T_f) s^2 + (K_P + K_I T_f) s + K_I``: the cubic of
:mod:`lapgrasp.controllers.integral` as ``T_f -> 0``, and a lag that Routh-Hurwitz
holds to ``a_3 a_2 > a_4 a_1`` and ``a_3 a_2 a_1 > a_4 a_1^2 + a_3^2 a_0`` (checked on the
error loop's poles, :meth:`ComputedTorqueFilteredPID.error_loops`). ``lp`` holds ``1 / T_f``
per joint. The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..analysis import ErrorLoop, continuous_stable
from ..exceptions import ControllerError, UnstableGainsWarning
from ..loop.core import G_KD, G_KI, G_KP, W_AD, W_AREF, W_QD
from ..schema import Key
from . import integral
from .base import MODEL_KEYS, OPTION_KEYS, PD_KEYS, Controller, Gains, format_gains, gain_vector

if TYPE_CHECKING:
    from .._typing import FloatArray
    from ..model import Robot
    from .base import GainLike

#: The state: the error's integral (n), then the derivative filter's ``w`` (n).
NZ = "2nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = False
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, lp: FloatArray,
                 K: FloatArray, tw: FloatArray) -> None:
    """``a_d + K_P e + K_D (e - w) / T_f + K_I z`` [rad/s^2]: the velocity is not read.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]), ``w[W_AD]`` (Reference acceleration [rad/s^2]), ``w[W_AREF]``
            (Written: the reference acceleration [rad/s^2]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KP]`` (``K_P`` per joint [1/s^2]), ``gains[G_KD]`` (``K_D`` per joint [1/s]), ``gains[G_KI]``
            (``K_I`` per joint [1/s^3]).
        q: Position [rad].
        v: Velocity [rad/s]; unused here.
        z: The error's integral [rad s] (n), then the filter's ``w`` [rad] (n).
        lp: ``1 / T_f`` per joint [1/s].
        K: Unused here.
        tw: Unused here.
    """
    qd = w[W_QD]
    ad = w[W_AD]
    kp = gains[G_KP]
    kd = gains[G_KD]
    ki = gains[G_KI]
    a_ref = w[W_AREF]
    n = q.shape[0]
    for i in range(n):
        e = qd[i] - q[i]
        a_ref[i] = ad[i] + kp[i] * e + kd[i] * (e - z[n + i]) * lp[i] + ki[i] * z[i]


#: RNEA's torque [N m], as the integral law's (:func:`lapgrasp.controllers.integral.command`).
command = integral.command


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """``z' = e``, ``w' = (e - w) / T_f``.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses nothing.
        u: Unused here.
        q: Position [rad].
        v: Unused here.
        z: The integral (n), then ``w`` (n).
        M: Unused here.
        Y: Unused here.
        lp: ``1 / T_f`` per joint [1/s].
        tw: Unused here.
        zdot: Written: the rate of ``z``.
    """
    qd = w[W_QD]
    n = q.shape[0]
    for i in range(n):
        e = qd[i] - q[i]
        zdot[i] = e
        zdot[n + i] = (e - z[n + i]) * lp[i]


#: The torque one unit of the integral commands, ``k_i M_jj(q)``: the integral law's (back-calculation's scale).
torque_per_state = integral.torque_per_state


class ComputedTorqueFilteredPID(Controller):
    """Computed torque with PID, its derivative filtered with time constant ``T_f`` (no velocity feedback).

    ``a_ref = a_d + K_P e + K_D s / (T_f s + 1) e + K_I int(e)``, ``u = rnea(q, v, a_ref)``.

    Args:
        robot: As :class:`~lapgrasp.controllers.base.Controller`.
        gains: ``kp``, ``kd`` > 0 and ``ki`` >= 0 per joint (``ki = 0``: PD with a filtered derivative).
        filter_time: ``T_f`` [s] > 0 per joint, the derivative filter's time constant.
        allow_unstable: Warn instead of refusing gains whose error loop (the quartic) is unstable.
        saturate, feedforward, anti_windup, tracking_time: As the base class.
    """

    TOML_TYPE = "pid-filtered"
    EXAMPLE = ("paper-fig8", {"type": "pid-filtered", "T_f": 0.02}, 1.0)
    KEYS = PD_KEYS | {
        "ki": Key("K_I per joint (0: PD with a filtered derivative)", "1/s^3", 0.0),
        "T_f": Key("the derivative filter's time constant per joint", "s"),
        "allow_unstable": Key("accept gains whose error loop is unstable, with a warning", default=False,
                              kind="bool"),
    } | OPTION_KEYS | MODEL_KEYS
    ARGUMENTS = {"T_f": "filter_time"}
    name = "computed torque + PID, filtered derivative"
    integral = True

    def __init__(self, robot: Robot, gains: Gains, filter_time: GainLike, *, allow_unstable: bool = False,
                 saturate: bool = False, feedforward: bool = False, anti_windup: str | None = None,
                 tracking_time: float = 0.05) -> None:
        self.filter_time = gain_vector("T_f", filter_time, robot.nv)
        if np.any(self.filter_time <= 0):
            raise ControllerError(f"T_f must be > 0 s for every joint, got {self.filter_time}")
        self.robot_joint_names = list(robot.joint_names)
        super().__init__(robot, gains, saturate=saturate, feedforward=feedforward, allow_unstable=allow_unstable,
                         anti_windup=anti_windup, tracking_time=tracking_time)
        self.law_parameters = 1.0 / self.filter_time

    def _validate_gains(self, gains: Gains, *, allow_unstable: bool) -> None:
        for name, g in (("kp", gains.kp), ("kd", gains.kd)):
            if np.any(g <= 0):
                raise ControllerError(f"{name} must be > 0 for every joint, got {g}")
        if np.any(gains.ki < 0):
            raise ControllerError(f"ki must be >= 0 for every joint, got {gains.ki}")
        for loop, tf in zip(self._loops(gains), self.filter_time, strict=True):
            if not continuous_stable(loop):
                msg = (f"gains and T_f leave the error loop of {loop.label} unstable (T_f s^4 + s^3 + "
                       f"(kd + kp T_f) s^2 + (kp + ki T_f) s + ki fails Routh-Hurwitz); lower T_f = "
                       f"{tf:g} s or ki, or pass allow_unstable=True")
                if not allow_unstable:
                    raise ControllerError(msg)
                warnings.warn(msg, UnstableGainsWarning, stacklevel=4)
                return

    def _state_size(self, robot: Robot) -> int:
        return 2 * robot.nv

    def _loops(self, gains: Gains) -> list[ErrorLoop]:
        """Per joint, ``x = (e, e', z, w)`` on the exact model: ``e'' = -(K_P e + K_D (e - w) / T_f + K_I z)``.

        Without an integral (``ki = 0``) ``z`` only accumulates, and is left out: its pole at 0 is no mode.
        """
        loops = []
        for name, kp, kd, ki, tf in zip(self.robot_joint_names, gains.kp, gains.kd, gains.ki, self.filter_time,
                                        strict=True):
            A = np.array([[0.0, 1.0, 0.0, 0.0],
                          [-(kp + kd / tf), 0.0, -ki, kd / tf],
                          [1.0, 0.0, 0.0, 0.0],
                          [1.0 / tf, 0.0, 0.0, -1.0 / tf]])
            loops.append(ErrorLoop(f"joint {name!r}", A if ki else A[np.ix_([0, 1, 3], [0, 1, 3])]))
        return loops

    def error_loops(self) -> list[ErrorLoop]:
        """Per joint, the quartic loop in ``(e, e', z, w)`` (a cubic in ``(e, e', w)`` when ``ki = 0``)."""
        return self._loops(self.gains)

    def describe(self) -> str:
        """One line naming the controller, its gains and its filter."""
        g = self.gains
        return (f"{self.name} (kp={format_gains(g.kp)}, kd={format_gains(g.kd)}, ki={format_gains(g.ki)}, "
                f"T_f={format_gains(self.filter_time)} s)")
