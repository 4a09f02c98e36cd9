"""Computed torque with PD that cancels a momentum observer's disturbance estimate.

``u = rnea(q, v, a_d + K_D e' + K_P e) - r``, ``r = K_O (M(q) v - w)``,
``w' = u + C(q, v)^T v - g(q) + r`` (De Luca and Mattone 2003): on an exact
model ``r' = K_O (d - r)``. The rate reads the command as applied (after
saturation), so the estimate stays right while saturated.
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from scipy.linalg.blas import dsymv

from ..analysis import ErrorLoop
from ..exceptions import ControllerError
from ..loop.core import G_KO, W_CTV, W_G, W_P, W_TAU
from ..schema import Key
from . import pd
from .base import MODEL_KEYS, OPTION_KEYS, PD_KEYS, Controller, Gains, format_gains, gain_vector

if TYPE_CHECKING:
    from .._typing import FloatArray
    from ..model import Robot
    from .base import GainLike

NZ = "nv"
USES_MASS = False
USES_MOMENTUM = True
USES_REGRESSOR = False
USES_TASK = False

#: The PD reference acceleration a_d + K_D e' + K_P e [rad/s^2], as computed torque with PD.
acceleration = pd.acceleration


def command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``tau - r`` with ``r = K_O (p - w)`` [N m].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_TAU]`` (``rnea(q, v, a_ref)`` [N m]), ``w[W_P]`` (``p = M(q) v`` [N m s] (``USES_MOMENTUM``)).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KO]`` (``K_O`` per joint [1/s]).
        z: The observer state ``w`` [N m s].
        u: Written: the command before saturation [N m].
    """
    tau = w[W_TAU]
    ko = gains[G_KO]
    p = w[W_P]
    for i in range(tau.shape[0]):
        u[i] = tau[i] - ko[i] * (p[i] - z[i])


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """``w' = u + C^T v - g + r`` [N m].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses ``w[W_P]``
            (``p = M(q) v`` [N m s] (``USES_MOMENTUM``)), ``w[W_CTV]`` (``C(q, v)^T v`` [N m] (``USES_MOMENTUM``)),
            ``w[W_G]`` (``g(q)`` [N m] (``USES_MOMENTUM``)).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KO]`` (``K_O`` per joint [1/s]).
        u: The command as applied, after saturation [N m].
        q: Position [rad].
        z: The observer state ``w`` [N m s].
        zdot: Written: the rate of ``z``.
    """
    ko = gains[G_KO]
    p = w[W_P]
    ctv = w[W_CTV]
    g = w[W_G]
    for i in range(q.shape[0]):
        zdot[i] = u[i] + ctv[i] - g[i] + ko[i] * (p[i] - z[i])


class ComputedTorqueObserver(Controller):
    """Computed torque with PD that cancels a momentum observer's disturbance estimate.

    ``u = rnea(q, v, a_d + K_D e' + K_P e) - r``, ``r = K_O (M(q) v - w)``,
    ``w' = u + C(q, v)^T v - g(q) + r``: ``r`` follows the disturbance torque
    as ``r' = K_O (d - r)`` (De Luca and Mattone 2003). The observer reads the
    command as applied, so it keeps estimating correctly while saturated.

    Args:
        robot: As :class:`~lapgrasp.controllers.base.Controller` (no mimic joints).
        gains: ``kp``, ``kd`` per joint; ``ki`` must be zero.
        observer_gain: ``K_O`` [1/s] > 0, scalar or one per joint.
        saturate: As the base class.
        feedforward: As the base class.
        anti_windup: As the base class.
        tracking_time: As the base class.
    """

    TOML_TYPE = "computed-torque-observer"
    EXAMPLE = ("paper-pd-disturbed", {"type": "computed-torque-observer", "observer_gain": 50.0}, 1.0)
    KEYS = PD_KEYS | {"observer_gain": Key("K_O per joint, the observer's rate", "1/s")} | OPTION_KEYS | MODEL_KEYS
    name = "computed torque + momentum observer"
    integral = False

    def __init__(self, robot: Robot, gains: Gains, *, observer_gain: GainLike, saturate: bool = False,
                 feedforward: bool = False, anti_windup: str | None = None, tracking_time: float = 0.05) -> None:
        robot._refuse_mimic("the momentum observer (it needs computeCoriolisMatrix)")
        ko = gain_vector("observer_gain", observer_gain, robot.nv)
        if np.any(ko <= 0):
            raise ControllerError(f"observer_gain must be > 0 1/s for every joint, got {ko}")
        super().__init__(robot, gains, saturate=saturate, feedforward=feedforward, anti_windup=anti_windup,
                         tracking_time=tracking_time)
        self.ko = ko

    def _state_size(self, robot: Robot) -> int:
        return robot.nv

    def initial_state(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> FloatArray:
        """``w = M(q0) v0``, so that the estimate starts at zero (zero when ``q0`` or ``v0`` is not given).

        Args:
            q0: The initial position [rad], or ``None``.
            v0: The initial velocity [rad/s], or ``None``.
        """
        if v0 is None or q0 is None:
            return np.zeros(self.nz)
        p: FloatArray = dsymv(1.0, pin.crba(self.model, self.data, np.asarray(q0, float)), np.asarray(v0, float))
        return p

    def error_loops(self) -> list[ErrorLoop]:
        """The PD loop per joint, and the observer's first-order loop ``r' = K_O (d - r)`` per joint."""
        return super().error_loops() + [ErrorLoop.first_order(f"the observer of joint {name!r}", float(ko))
                                        for name, ko in zip(self.robot.joint_names, self.ko, strict=True)]

    def describe(self) -> str:
        """One line naming the controller, its gains and its observer gain."""
        return super().describe()[:-1] + f", ko={format_gains(self.ko)})"



def observer_estimate(controller: Controller, q: FloatArray, v: FloatArray, z: FloatArray) -> FloatArray:
    """The disturbance estimate ``r = K_O (M(q) v - w)`` [N m] of a momentum observer, per sample.

    Args:
        controller: A controller with a momentum law (:class:`ComputedTorqueObserver`).
        q: Samples of position [rad] (a result's ``q``), shape ``(T, n)``.
        v: Samples of velocity [rad/s] (a result's ``v``), shape ``(T, n)``.
        z: Samples of the observer state (a result's ``z``), shape ``(T, n)``.

    Raises:
        ControllerError: the controller has no observer.
    """
    if not isinstance(controller, ComputedTorqueObserver):
        raise ControllerError(f"{type(controller).__name__} has no disturbance observer")
    q, v, z = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, z))
    model, data = controller.model, controller.data
    mv = np.array([dsymv(1.0, pin.crba(model, data, qk), vk) for qk, vk in zip(q, v, strict=True)])
    r: FloatArray = controller.ko * (mv - z)
    return r
