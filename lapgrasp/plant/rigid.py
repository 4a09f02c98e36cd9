"""The plant's first component: the rigid body's joints, with the URDF's viscous damping and Coulomb friction.

The rigid-body dynamics themselves are the loop's ``p_aba`` on the plant's model; this component adds the
joints' passive torque ``-b v - f tanh(v / eps)`` (:meth:`lapgrasp.model.Robot.passive_torque`) to what
drives them. It has no state.

This file shows a component's interface (:mod:`lapgrasp.loop.components`): ``force(q, v, x, pp, u, tau)``
adds the component's joint torque to ``tau``; ``rate(q, v, x, pp, u, xdot)`` writes its state's rate; both
are plain Python that numba compiles. ``pp`` is the component's slice of a point's parameters, laid out by
its class's :meth:`~lapgrasp.plant.base.Component.parameters`, here ``[lossy, 1/eps, b (n), f (n)]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import SimulationError
from ..model import FRICTION_VELOCITY_SCALE
from .base import Component

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .._typing import FloatArray
    from ..model import Robot

#: The command drives the joints themselves (through the rigid gear the URDF's armature models).
TAKES_COMMAND = False
#: ``pp``'s slots: losses on (1) or off (0; the arithmetic is skipped), ``1 / eps`` [s/rad], then b and f per joint.
P_LOSSY, P_INV_EPS, P_DAMPING = 0, 1, 2


def force(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, tau: FloatArray) -> None:
    """Add the joints' damping and friction torque to ``tau`` [N m].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The component's state (none).
        pp: ``[lossy, 1/eps, damping (n), friction (n)]``.
        u: The command [N m] (the loop applies it to the joints: :data:`TAKES_COMMAND` is false).
        tau: The joint torque, added to.
    """
    if pp[P_LOSSY] != 0.0:
        n = q.shape[0]
        inv_eps = pp[P_INV_EPS]
        for i in range(n):
            tau[i] = tau[i] - pp[P_DAMPING + i] * v[i] - pp[P_DAMPING + n + i] * math.tanh(v[i] * inv_eps)


def rate(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, xdot: FloatArray) -> None:
    """The rate of the component's state: it has none.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The component's state (none).
        pp: Its parameters.
        u: The command [N m].
        xdot: Written: nothing.
    """


@dataclass(frozen=True)
class RigidBody(Component):
    """The rigid body's joint losses: viscous damping and Coulomb friction, smoothed over ``eps``.

    Attributes:
        damping: Viscous damping per joint [N m s/rad].
        friction: Coulomb friction per joint [N m].
        eps: The velocity [rad/s] over which ``tanh(v / eps)`` smooths the friction's sign.
    """

    FILE = "rigid"
    POINT_KEYS = ("damping", "friction")

    damping: FloatArray = field(default_factory=lambda: np.zeros(0))
    friction: FloatArray = field(default_factory=lambda: np.zeros(0))
    eps: float = FRICTION_VELOCITY_SCALE

    def __post_init__(self) -> None:
        for name in ("damping", "friction"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float)).copy()
            if value.ndim != 1 or not np.all(np.isfinite(value) & (value >= 0)):
                raise SimulationError(f"the joints' {name} must be finite numbers >= 0, one per joint; got {value}")
            object.__setattr__(self, name, value)
        if self.damping.shape != self.friction.shape:
            raise SimulationError(f"damping {self.damping.shape} and friction {self.friction.shape} must give one "
                                  "value per joint each")
        if not (math.isfinite(self.eps) and self.eps > 0):
            raise SimulationError(f"the friction's smoothing velocity eps must be > 0 rad/s, got {self.eps}")

    @classmethod
    def of(cls, robot: Robot) -> RigidBody:
        """The robot's own losses, from its URDF's ``<dynamics damping friction>``.

        Args:
            robot: The plant.
        """
        return cls(damping=robot.damping, friction=robot.friction)

    def check(self, n: int, joint_names: Sequence[str]) -> None:
        """Refuse losses not given one per joint.

        Args:
            n: The plant's joints.
            joint_names: Their names.
        """
        if self.damping.shape != (n,):
            raise SimulationError(f"the rigid body's losses are for {self.damping.size} joints; the plant has {n} "
                                  f"({', '.join(joint_names)})")

    def parameters(self) -> FloatArray:
        """``[lossy, 1/eps, damping, friction]``."""
        lossy = float(np.any(self.damping) or np.any(self.friction))
        return np.concatenate([[lossy, 1.0 / self.eps], self.damping, self.friction])
