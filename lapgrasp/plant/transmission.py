"""Cables between the servos and the joints: an elastic tendon-sheath transmission with capstan friction.

The paper's grasper is worked by towing cables from servo motors through the rod, and it names hysteresis
as one of its two main control problems. This component puts, between the command and
the joints it covers, ``m`` motors (the actuators' angles ``theta`` after their gearheads), a coupling ``C``
from the actuators to the joints (the dVRK's ``ActuatorToJointPosition``) and elastic cables through
sheaths:

    B theta'' = C^T u - b theta' - C^T tau_e,          tau_e = K (C theta - q) + D (C theta' - q'),
    the joint feels  tau_j = exp(-mu Theta s) tau_e,    s' = (w - |w| s) / eps,   w = q' tanh(tau_e / tau_eps).

- The command ``u`` is in joint space, as every law gives it; the motors apply ``C^T u``, which reaches the
  joints in statics as ``exp(-mu Theta s) u`` (``u`` without sheath friction; :data:`TAKES_COMMAND`: the loop
  does not apply it to the covered joints). The covered joints' URDF armature is taken off the plant
  (:meth:`Transmission.plant_theta`): their rotors are the motors here.
- ``K`` and ``D`` are the cables' stiffness and damping per joint (an antagonistic pair of cables of
  modulus E, section A and length L on a pulley of radius r: ``K = 2 E A r^2 / L``).
- The tendon-sheath friction is Kaneko's capstan law: the tension reaching the joint is the motor side's
  times ``exp(-mu Theta)`` while the motor drives the joint (``s = +1``) and ``exp(+mu Theta)`` while the
  joint drives back (``s = -1``), ``Theta`` the sheath's total bend. ``s`` is a Dahl friction state: it
  follows the sign of ``q' tau_e`` over a pre-sliding travel ``eps`` [rad], so the switch of direction is
  smooth and the loop stays integrable; the switch is the hysteresis and the apparent backlash.

The power it dissipates is exactly ``b |theta'|^2 + D |C theta' - q'|^2 + sum q'_j tau_e,j (1 - exp(-mu Theta_j
s_j))`` (:meth:`Transmission.powers`), so the motors' work equals the kinetic, elastic and dissipated energy.
Joints it does not cover are driven by the command directly.

What the controller measures is the run's choice (``sensing``): the joints themselves (``"joints"``, ideal), or
the motor encoders (``"motors"``, the clinical case): the controller's joint estimate is then the
motor-implied ``q^ = C theta``, ``v^ = C theta'`` (:func:`sense`), blind to the cables' stretch and the
sheaths' lag.

Defaults are estimates: steel cable (E 193 GPa) of 0.45 mm over 0.4 m on a 5 mm pulley gives
``K = 2 E A r^2 / L`` of about 3.8 N m/rad per pair; a RAVEN-like reflected motor inertia 1e-5 kg m^2, damping
1e-4 N m s/rad; a sheath bent by a quarter turn with mu 0.1 gives mu Theta of about 0.16.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import SimulationError
from ..schema import REQUIRED, Key
from .base import Component

if TYPE_CHECKING:
    from collections.abc import Sequence

    from .._typing import FloatArray

#: The command drives the motors, not the joints it covers.
TAKES_COMMAND = True
#: ``pp``'s head: the number of covered joints ``m``, then from ``P_INDEX`` their indices, ``C`` (m x m, row by
#: row), then per joint ``B``, ``b``, ``K``, ``D``, ``mu Theta``; then ``eps`` [rad], ``tau_eps`` [N m] and the
#: sensing (1: the motor encoders, 0: the joints).
P_M, P_INDEX = 0, 1
#: What the controller may measure (:attr:`Transmission.sensing`).
SENSING = ("joints", "motors")
#: The couplings lapgrasp ships, by name: actuator angles to joint angles (rows: joints; columns: actuators).
COUPLINGS = {
    # the dVRK's ProGrasp forceps (sawIntuitiveResearchKit share/tool/PROGRASP_FORCEPS_420093.json):
    # roll, wrist pitch, wrist yaw and the jaw from four actuators
    "prograsp": ((-1.5631, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, -0.5068, -0.5135, -0.5135),
                 (0.0, 0.0, -0.5279, 0.5279)),
}

#: A scenario's ``[transmission]`` keys, each with the default of :class:`Transmission`'s field of that name.
KEYS = {
    "joints": Key("the joints the cables drive, in the coupling's row order (the others take the command directly)",
                  "", REQUIRED, "names"),
    "coupling": Key("actuator to joint angles, one row per joint (default: identity, or the instrument's)", "", None,
                    "rows"),
    "instrument": Key("a shipped instrument's coupling instead: prograsp (the dVRK's ProGrasp forceps)", "", None,
                      "text"),
    "inertia": Key("each actuator's rotor inertia reflected through its gearhead", "kg m^2", 1e-5, "vector"),
    "motor_damping": Key("each actuator's viscous damping", "N m s/rad", 1e-4, "vector"),
    "stiffness": Key("each joint's cable stiffness, 2 E A r^2 / L of its pair (an estimate)", "N m/rad", 3.8,
                     "vector"),
    "damping": Key("each joint's cable damping", "N m s/rad", 0.02, "vector"),
    "friction": Key("each sheath's mu Theta, friction coefficient times total bend (an estimate)", "", 0.16,
                    "vector"),
    "presliding": Key("the Dahl state's pre-sliding travel eps", "rad", 1e-3, "positive"),
    "tension_scale": Key("tau_eps, below which the tension's sign is smoothed", "N m", 1e-4, "positive"),
    "sensing": Key("what the controller measures: joints (ideal) or motors (the encoders: q = C theta)", "",
                   "joints", "text"),
}


def force(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, tau: FloatArray) -> None:
    """Add the cables' torque on the joints they cover, and the command on the others, to ``tau`` [N m].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: ``(theta (m), theta' (m), s (m))``.
        pp: The parameters (``P_*``).
        u: The command [N m], in joint space.
        tau: The joint torque, added to.
    """
    n = q.shape[0]
    m = int(pp[P_M])
    c = P_INDEX + m  # C's first entry
    per = c + m * m  # the per-joint rows: B, b, K, D, mu Theta
    for i in range(n):  # a joint no cable drives takes the command itself
        covered = False
        for a in range(m):
            if int(pp[P_INDEX + a]) == i:
                covered = True
        if not covered:
            tau[i] += u[i]
    for a in range(m):
        j = int(pp[P_INDEX + a])
        qc = 0.0
        vc = 0.0
        for b in range(m):
            qc += pp[c + a * m + b] * x[b]
            vc += pp[c + a * m + b] * x[m + b]
        te = pp[per + 2 * m + a] * (qc - q[j]) + pp[per + 3 * m + a] * (vc - v[j])
        tau[j] += math.exp(-pp[per + 4 * m + a] * x[2 * m + a]) * te


def sense(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, qs: FloatArray, vs: FloatArray) -> None:
    """The joint state the controller measures: the motor-implied one, or the joints' own.

    ``C theta``, ``C theta'`` on the joints the cables drive when the motors are sensed.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: ``(theta (m), theta' (m), s (m))``.
        pp: The parameters (``P_*``).
        qs: Written: the measured position [rad].
        vs: Written: the measured velocity [rad/s].
    """
    m = int(pp[P_M])
    c = P_INDEX + m
    for i in range(q.shape[0]):
        qs[i] = q[i]
        vs[i] = v[i]
    if pp[c + m * m + 5 * m + 2] == 0.0:
        return  # the joints are measured
    for a in range(m):
        j = int(pp[P_INDEX + a])
        qc = 0.0
        vc = 0.0
        for b in range(m):
            qc += pp[c + a * m + b] * x[b]
            vc += pp[c + a * m + b] * x[m + b]
        qs[j] = qc
        vs[j] = vc


def rate(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, xdot: FloatArray) -> None:
    """The rates of the motors' angles and velocities and of the friction states.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: ``(theta (m), theta' (m), s (m))``.
        pp: The parameters (``P_*``).
        u: The command [N m], in joint space.
        xdot: Written: the states' rates.
    """
    m = int(pp[P_M])
    c = P_INDEX + m
    per = c + m * m
    eps = pp[per + 5 * m]
    tau_eps = pp[per + 5 * m + 1]
    for a in range(m):  # each joint's u - tau_e first, in the rows of s' (overwritten below)
        j = int(pp[P_INDEX + a])
        qc = 0.0
        vc = 0.0
        for b in range(m):
            qc += pp[c + a * m + b] * x[b]
            vc += pp[c + a * m + b] * x[m + b]
        te = pp[per + 2 * m + a] * (qc - q[j]) + pp[per + 3 * m + a] * (vc - v[j])
        xdot[2 * m + a] = u[j] - te
        w = v[j] * math.tanh(te / tau_eps)  # the cable's slide, signed by its tension (Dahl's input)
        xdot[a] = (w - abs(w) * x[2 * m + a]) / eps  # s', parked in theta's rows until they are free
    for b in range(m):  # B theta'' = C^T (u - tau_e) - b theta'
        f = -pp[per + m + b] * x[m + b]
        for a in range(m):
            f += pp[c + a * m + b] * xdot[2 * m + a]
        xdot[m + b] = f / pp[per + b]
    for a in range(m):
        xdot[2 * m + a] = xdot[a]
        xdot[a] = x[m + a]  # theta' is the angles' rate


@dataclass(frozen=True)
class Transmission(Component):
    """Elastic cables through sheaths between the motors and the joints, with capstan friction (a Dahl state).

    The model is this file's docstring.

    Attributes:
        joints: The joints the cables drive, in the coupling's row order.
        coupling: Actuator to joint angles, one row per joint (``None``: identity, or the instrument's).
        instrument: A name of :data:`COUPLINGS` whose coupling this is (``None``: ``coupling``'s).
        inertia: Each actuator's reflected rotor inertia [kg m^2] (scalar or one per actuator).
        motor_damping: Each actuator's viscous damping [N m s/rad].
        stiffness: Each joint's cable stiffness [N m/rad].
        damping: Each joint's cable damping [N m s/rad].
        friction: Each sheath's ``mu Theta``.
        presliding: The Dahl state's pre-sliding travel [rad].
        tension_scale: ``tau_eps`` [N m].
        sensing: What the controller measures: ``"joints"`` or ``"motors"`` (:func:`sense`).
        index: The joints' indices, resolved for a plant (:meth:`resolve`).
    """

    FILE = "transmission"
    SECTION = "transmission"
    KEYS = KEYS
    POINT_KEYS = ("inertia", "motor_damping", "stiffness", "damping", "friction", "presliding")

    joints: tuple[str, ...] = ()
    coupling: Any = None
    instrument: str | None = None
    inertia: Any = KEYS["inertia"].default
    motor_damping: Any = KEYS["motor_damping"].default
    stiffness: Any = KEYS["stiffness"].default
    damping: Any = KEYS["damping"].default
    friction: Any = KEYS["friction"].default
    presliding: float = KEYS["presliding"].default
    tension_scale: float = KEYS["tension_scale"].default
    sensing: str = KEYS["sensing"].default
    index: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        joints = tuple(str(j) for j in self.joints)
        m = len(joints)
        if not m or len(set(joints)) != m:
            raise SimulationError(f"a transmission drives one or more distinct joints; got {list(self.joints)}")
        object.__setattr__(self, "joints", joints)
        coupling = self.coupling
        if self.instrument is not None:
            if self.instrument not in COUPLINGS:
                raise SimulationError(f"instrument {self.instrument!r} is unknown; choose one of "
                                      f"{', '.join(COUPLINGS)}, or give the coupling's rows")
            shipped = np.array(COUPLINGS[self.instrument])
            if coupling is not None and not np.array_equal(np.asarray(coupling, float), shipped):
                raise SimulationError("give the instrument or the coupling's rows, not both")
            coupling = COUPLINGS[self.instrument]
        C = np.eye(m) if coupling is None else np.array(coupling, dtype=float)
        if C.shape != (m, m) or not np.all(np.isfinite(C)) or abs(np.linalg.det(C)) < 1e-9:
            raise SimulationError(f"the coupling must be an invertible {m} x {m} matrix of numbers (one row per joint "
                                  f"of {', '.join(joints)}); got shape {C.shape}")
        object.__setattr__(self, "coupling", tuple(tuple(float(c) for c in row) for row in C))
        for name in ("inertia", "motor_damping", "stiffness", "damping", "friction"):
            positive = name in ("inertia", "stiffness")
            given = np.asarray(getattr(self, name), dtype=float).ravel()
            value = np.broadcast_to(given, (m,)) if given.size in (1, m) else given
            if value.shape != (m,) or not np.all(np.isfinite(value) & ((value > 0) if positive else (value >= 0))):
                raise SimulationError(f"the transmission's {name} must be {'> 0' if positive else '>= 0'}, a number or "
                                      f"one per joint ({m}); got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(x) for x in value))
        if self.sensing not in SENSING:
            raise SimulationError(f"sensing {self.sensing!r} is unknown; choose one of {', '.join(SENSING)}")
        for name in ("presliding", "tension_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise SimulationError(f"the transmission's {name} must be a number > 0, got {value!r}")

    @property
    def state_names(self) -> tuple[str, ...]:
        """The actuators' angles and velocities, then the friction states, each by its joint."""
        return (*(f"theta_{j}" for j in self.joints), *(f"dtheta_{j}" for j in self.joints),
                *(f"s_{j}" for j in self.joints))

    @property
    def C(self) -> FloatArray:  # noqa: N802 - the coupling's usual name
        """The coupling, ``(m, m)``."""
        return np.array(self.coupling, dtype=float)

    def check(self, n: int, joint_names: Sequence[str]) -> None:
        """Refuse joints the plant does not have.

        Args:
            n: The plant's joints.
            joint_names: Their names.
        """
        missing = [j for j in self.joints if j not in joint_names]
        if missing:
            raise SimulationError(f"the transmission drives joints {', '.join(missing)}, which the plant does not "
                                  f"have; it has {', '.join(joint_names)}")

    def resolve(self, joint_names: Sequence[str]) -> Transmission:
        """This transmission, checked, with its joints' indices among ``joint_names``.

        Args:
            joint_names: The plant's joints.
        """
        self.check(len(joint_names), joint_names)
        return dataclasses.replace(self, index=tuple(list(joint_names).index(j) for j in self.joints))

    def plant_theta(self, theta: FloatArray, n: int) -> FloatArray:
        """The plant's parameters with the covered joints' armature taken off: the rotors are the motors here.

        The URDF's armature is a rotor's inertia reflected through a rigid gear; with the cables between, the
        rotor is this component's ``inertia``, on the motor side.

        Args:
            theta: The plant's parameters (the armature per joint last).
            n: The plant's joints.
        """
        out = np.array(theta, dtype=float)
        for j in self._indices():
            out[out.size - n + j] = 0.0
        return out

    def initial_state(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """The motors where the cables are slack-free and unstretched at ``(q, v)``; the friction states zero.

        Args:
            q: Initial position [rad].
            v: Initial velocity [rad/s].
        """
        idx = list(self._indices())
        C = self.C
        return np.concatenate([np.linalg.solve(C, np.asarray(q)[idx]), np.linalg.solve(C, np.asarray(v)[idx]),
                               np.zeros(len(idx))])

    def _indices(self) -> tuple[int, ...]:
        if len(self.index) != len(self.joints):
            raise SimulationError("the transmission's joints are not resolved; a run resolves them (resolve)")
        return self.index

    def parameters(self) -> FloatArray:
        """``[m, indices, C row by row, B, b, K, D, mu Theta, eps, tau_eps, motors sensed]``."""
        m = len(self.joints)
        return np.array([m, *self._indices(), *self.C.ravel(), *self.inertia, *self.motor_damping, *self.stiffness,
                         *self.damping, *self.friction, self.presliding, self.tension_scale,
                         float(self.sensing == "motors")], dtype=float)

    def powers(self, q: FloatArray, v: FloatArray, x: FloatArray, u: FloatArray) -> dict[str, FloatArray]:
        """Per sample: the motors' input power and each dissipation [W], and the stored energies [J].

        An independent numpy form of the model (not :func:`force`'s arithmetic), for energy balances.

        Args:
            q: Positions [rad], ``(T, n)``.
            v: Velocities [rad/s], ``(T, n)``.
            x: This component's states, ``(T, 3 m)``.
            u: The commands [N m], ``(T, n)``.

        Returns:
            ``input`` (the motors' ``theta'^T C^T u``), ``motor_damping``, ``cable_damping``, ``friction`` (the
            sheaths'), ``motor_kinetic`` and ``elastic`` (energies).
        """
        idx = list(self._indices())
        m = len(idx)
        C = self.C
        theta, dtheta, s = x[:, :m], x[:, m:2 * m], x[:, 2 * m:]
        stretch, rate = theta @ C.T - q[:, idx], dtheta @ C.T - v[:, idx]
        K, D, B = np.array(self.stiffness), np.array(self.damping), np.array(self.inertia)
        te = K * stretch + D * rate
        return {"input": np.sum((dtheta @ C.T) * u[:, idx], axis=1),
                "motor_damping": np.sum(np.array(self.motor_damping) * dtheta**2, axis=1),
                "cable_damping": np.sum(D * rate**2, axis=1),
                "friction": np.sum(v[:, idx] * te * (1 - np.exp(-np.array(self.friction) * s)), axis=1),
                "motor_kinetic": 0.5 * np.sum(B * dtheta**2, axis=1), "elastic": 0.5 * np.sum(K * stretch**2, axis=1)}
