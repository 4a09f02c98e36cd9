"""Disturbance torques d(t) acting on the plant (the paper's eq. 5).

``M(q) a + C(q, v) v + g(q) = u + d``. The paper models surgeon hand tremor
as a constant, bounded ``d`` (eq. 6). A disturbance is *measurable* when a
sensor reports it to the controller, which may then feed it forward (the
paper's title); an unmeasured one is seen only by the plant.

Most disturbances are joint torques given as functions of time. A
:class:`ToolForce` is a force at a frame of the tool instead: the plant feels
``d = J(q)^T F(t)``, which the simulator evaluates at the state of every
integrator stage.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np

from .exceptions import DisturbanceError
from .schema import Declared, Key, read_keys, registry
from .tremor import TremorSignal

if TYPE_CHECKING:
    from ._typing import FloatArray
    from .model import Robot


def _vector(name: str, value: float | Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise DisturbanceError(f"{name} must be a finite scalar or vector, got {value!r}")
    return arr


@dataclass
class Sensor:
    """How a measurable disturbance reaches the controller.

    The controller sees ``d(t - delay) + noise``, the noise Gaussian with
    standard deviation ``noise_std`` [N m], drawn from ``seed``: repeatable.

    Args:
        noise_std: [N m], >= 0.
        delay: [s], >= 0.
        seed: Seed of the noise generator.
    """

    noise_std: float = 0.0
    delay: float = 0.0
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)
    #: Its keys in a scenario's ``[disturbance.sensor]``.
    KEYS: ClassVar[dict[str, Key]] = {
        "noise_std": Key("standard deviation of the measurement noise", "N m", 0.0, "number"),
        "delay": Key("measurement delay", "s", 0.0, "number"),
        "seed": Key("seed of the noise", "", 0, "seed"),
    }

    def __post_init__(self) -> None:
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise DisturbanceError(f"sensor noise_std must be >= 0 N m, got {self.noise_std}")
        if not (np.isfinite(self.delay) and self.delay >= 0):
            raise DisturbanceError(f"sensor delay must be >= 0 s, got {self.delay}")
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from ``seed``."""
        self._rng = np.random.default_rng(self.seed)

    def read(self, disturbance: Disturbance, t: float, n: int) -> np.ndarray:
        """The measurement of ``disturbance`` at time ``t``.

        Args:
            disturbance: The disturbance measured.
            t: The time [s].
            n: The plant's number of velocity coordinates.
        """
        d = disturbance.torque(t - self.delay, n) if t >= self.delay else np.zeros(n)
        if self.noise_std > 0:
            d = d + self._rng.normal(0.0, self.noise_std, n)
        return d


class Disturbance(ABC, Declared):
    """Base class: a torque ``d(t)`` [N m] added to the plant's input.

    A scenario's ``[disturbance]`` (:class:`lapgrasp.schema.Declared`).

    Attributes:
        measurable: Whether a controller may read it (through ``sensor``).
        sensor: The sensor a measurable disturbance is read through.
    """

    measurable: bool = False
    sensor: Sensor | None = None
    #: The frame a tool force acts at; ``None`` for a joint torque.
    frame: str | None = None
    SECTION = "disturbance"

    @abstractmethod
    def torque(self, t: float, n: int) -> np.ndarray:
        """``d(t)`` [N m] for a plant with ``n`` velocity coordinates.

        Args:
            t: The time [s].
            n: The plant's number of velocity coordinates.
        """

    def torques(self, t: np.ndarray, n: int) -> np.ndarray:
        """``d`` at every time of ``t`` [s], shape ``(len(t), n)``.

        Args:
            t: The times [s].
            n: The plant's number of velocity coordinates.
        """
        return np.array([self.torque(float(tk), n) for tk in t]).reshape(len(t), n)

    def bound(self, n: int) -> float:
        """An upper bound of ``||d(t)||_2`` over all time (the paper's eq. 6).

        Args:
            n: The plant's number of velocity coordinates.
        """
        return float("inf")

    def measure(self, t: float, n: int) -> np.ndarray:
        """What the controller reads at time ``t``.

        Args:
            t: The time [s].
            n: The plant's number of velocity coordinates.

        Raises:
            DisturbanceError: if the disturbance is not measurable.
        """
        if not self.measurable:
            raise DisturbanceError("this disturbance is not measurable; declare measurable=True to feed it forward")
        return (self.sensor or Sensor()).read(self, t, n)

    def check_size(self, n: int) -> None:
        """Raise unless the disturbance applies to ``n`` joints.

        Args:
            n: The plant's number of velocity coordinates.
        """
        self.torque(0.0, n)


@dataclass
class NoDisturbance(Disturbance):
    """``d = 0``."""

    TOML_TYPE = "none"

    def torque(self, t: float, n: int) -> np.ndarray:
        """Zero, ``(n,)``."""
        return np.zeros(n)

    def torques(self, t: np.ndarray, n: int) -> np.ndarray:
        """Zero, ``(len(t), n)``."""
        return np.zeros((len(t), n))

    def bound(self, n: int) -> float:
        """Zero."""
        return 0.0


@dataclass
class ConstantDisturbance(Disturbance):
    """A constant, bounded torque: the paper's Delta tau (eq. 6).

    Args:
        value: [N m] per joint (a scalar applies to all).
        measurable, sensor: See :class:`Disturbance`.
    """

    value: float | Sequence[float] | np.ndarray
    measurable: bool = False
    sensor: Sensor | None = None
    TOML_TYPE = "constant"
    KEYS = {"value": Key("the torque per joint", "N m"),
            "measurable": Key("whether a sensor reports it (feed-forward)", "", default=False, kind="bool"),
            "sensor": Key("how it is measured: [disturbance.sensor] below", "", None, "table")}

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> ConstantDisturbance:
        """The disturbance a scenario's table describes, with its ``sensor`` sub-table.

        The arguments and errors are :meth:`lapgrasp.schema.Declared.from_table`'s.
        """
        section = section or cls.SECTION
        kwargs = read_keys(section, cls.KEYS, table, n)
        if kwargs["sensor"] is not None:  # its own table, [disturbance.sensor]
            kwargs["sensor"] = Sensor(**read_keys(f"{section}.sensor", Sensor.KEYS, kwargs["sensor"], n))
        return cls(**kwargs)

    def __post_init__(self) -> None:
        self.value = _vector("disturbance value", self.value)

    def _sized(self, n: int) -> np.ndarray:
        value = cast("FloatArray", self.value)  # a vector, by __post_init__
        if value.size == 1:
            return np.full(n, value[0])
        if value.size != n:
            raise DisturbanceError(f"disturbance value has {value.size} entries; the plant has {n} joints")
        return value

    def torque(self, t: float, n: int) -> np.ndarray:
        """The value on every joint, ``(n,)`` [N m]."""
        return self._sized(n).copy()

    def torques(self, t: np.ndarray, n: int) -> np.ndarray:
        """The value at every time it is on, ``(len(t), n)`` [N m]."""
        on = np.asarray(t) >= self._t_on()
        return cast("FloatArray", on[:, None] * self._sized(n))

    def _t_on(self) -> float:
        return -np.inf

    def bound(self, n: int) -> float:
        """``||value||_2`` [N m]."""
        return float(np.linalg.norm(self._sized(n)))


@dataclass
class StepDisturbance(ConstantDisturbance):
    """A constant torque switched on at ``t0`` [s] (zero before).

    Attributes:
        value: [N m] per joint (a scalar applies to all).
        measurable, sensor: See :class:`Disturbance`.
        t0: When it switches on [s], default 0.
    """

    t0: float = 0.0
    TOML_TYPE = "step"
    KEYS = ConstantDisturbance.KEYS | {"t0": Key("when it switches on", "s", 0.0, "number")}

    def torque(self, t: float, n: int) -> np.ndarray:
        """The value on every joint from ``t0`` on, zero before, ``(n,)`` [N m]."""
        return self._sized(n).copy() if t >= self.t0 else np.zeros(n)

    def _t_on(self) -> float:
        return self.t0


@dataclass
class FunctionDisturbance(Disturbance):
    """Any time function ``fn(t) -> d`` [N m].

    Args:
        fn: The function; it must return a vector of the plant's size.
        bound_value: A known bound of ``||d||_2``, if any (default: unknown, inf).
        measurable, sensor: See :class:`Disturbance`.
    """

    fn: Callable[[float], Sequence[float] | np.ndarray]
    bound_value: float = float("inf")
    measurable: bool = False
    sensor: Sensor | None = None

    def torque(self, t: float, n: int) -> np.ndarray:
        """``fn(t)`` [N m], checked to be ``n`` entries."""
        d = np.asarray(self.fn(t), dtype=float).reshape(-1)
        if d.size != n:
            raise DisturbanceError(f"disturbance function returned {d.size} entries; the plant has {n} joints")
        return d

    def bound(self, n: int) -> float:
        """``bound_value``."""
        return self.bound_value


@dataclass
class PhysiologicalTremor(Disturbance):
    """Physiological hand tremor as a joint torque: :class:`lapgrasp.tremor.TremorSignal` in N m.

    Realistic torques at the wrist of an 8 mm tool are 0.01-0.05 N m (domain notes).

    Args:
        signal: The tremor; its amplitude is in N m.
        measurable, sensor: See :class:`Disturbance`.
    """

    signal: TremorSignal
    measurable: bool = False
    sensor: Sensor | None = None
    TOML_TYPE = "tremor"
    KEYS = TremorSignal.KEYS

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> PhysiologicalTremor:
        """The tremor a scenario's table describes (:meth:`lapgrasp.tremor.TremorSignal.from_table`).

        The arguments are :meth:`lapgrasp.schema.Declared.from_table`'s; a tremor it cannot be is a
        :class:`~lapgrasp.exceptions.ScenarioError` too.
        """
        return cls(TremorSignal.from_table(table, n, section or cls.SECTION))

    def _check(self, n: int) -> None:
        if self.signal.n != n:
            raise DisturbanceError(f"the tremor is for {self.signal.n} joints; the plant has {n}")

    def torque(self, t: float, n: int) -> np.ndarray:
        """The tremor ``x(t)`` [N m], ``(n,)``."""
        self._check(n)
        return self.signal(float(t))[0]

    def torques(self, t: np.ndarray, n: int) -> np.ndarray:
        """The tremor at every time of ``t`` [N m], ``(len(t), n)``."""
        self._check(n)
        return self.signal(np.asarray(t, dtype=float))[0]

    def bound(self, n: int) -> float:
        """``||A0 (1 + m) + D||_2`` [N m], the norm of the tremor's bound per joint."""
        self._check(n)
        return float(np.linalg.norm(self.signal.bound()))


@dataclass
class ToolForce(Disturbance):
    """A force ``F(t)`` [N] at a frame of the tool, in world axes: the plant feels ``J(q)^T F``.

    ``J`` is the translational part of the frame's world-aligned Jacobian,
    taken at the plant's state, so the joint torque changes with the pose: a
    force at the jaws loads the wrist pitch through a 19 mm lever and the yaw
    through a 10 mm one on the lapgrasp grasper. Hand tremor of about 1 N at
    the tip (1.5 N at its peaks) thus gives 0.01-0.03 N m at the wrist joints.

    Args:
        force: A :class:`lapgrasp.tremor.TremorSignal` of 3 components (N), or
            a constant 3-vector [N].
        frame: The frame it acts at (default ``tip``).

    Raises:
        DisturbanceError: a force of other than 3 components; asking to measure it.
    """

    force: TremorSignal | float | Sequence[float] | np.ndarray
    frame: str = "tip"
    _signal: bool = field(init=False, repr=False)  # a TremorSignal (else a constant vector)
    TOML_TYPE = "tool-force"
    KEYS = {"value": Key("the force along world x, y, z", "N", kind="xyz"),
            "frame": Key("the frame it acts at", "", "tip", "text")}

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> ToolForce:
        """The constant tool force a scenario's table describes.

        The arguments and errors are :meth:`lapgrasp.schema.Declared.from_table`'s; ``n`` is unused (the force
        has 3 components whatever the plant).
        """
        kwargs = read_keys(section or cls.SECTION, cls.KEYS, table, 3)
        return cls(kwargs["value"], kwargs["frame"])

    def __post_init__(self) -> None:
        self._signal = hasattr(self.force, "bound")
        if self._signal:
            signal = cast("TremorSignal", self.force)
            if signal.n != 3:
                raise DisturbanceError(f"a tool force has 3 components (x, y, z); the tremor has {signal.n}")
        else:
            force = _vector("tool force", cast("float | Sequence[float] | np.ndarray", self.force))
            self.force = force
            if force.size != 3:
                raise DisturbanceError(f"a tool force has 3 components (x, y, z) [N], got {force.size}")
        if not isinstance(self.frame, str) or not self.frame:
            raise DisturbanceError(f"a tool force needs a frame name, got {self.frame!r}")

    def forces(self, t: np.ndarray) -> np.ndarray:
        """``F`` [N] at every time of ``t``, shape ``(len(t), 3)``.

        Args:
            t: The times [s].
        """
        t = np.asarray(t, dtype=float)
        if self._signal:
            return cast("TremorSignal", self.force)(t)[0]
        return np.broadcast_to(cast("FloatArray", self.force), (t.size, 3)).copy()

    def torque_at(self, robot: Robot, q: np.ndarray, t: float) -> np.ndarray:
        """``J(q)^T F(t)`` [N m] on ``robot`` at ``q``.

        Args:
            robot: The plant, with the frame.
            q: Its configuration [rad].
            t: The time [s].
        """
        import pinocchio as pin

        J = pin.computeFrameJacobian(robot.model, robot.data, np.asarray(q, float), robot.frame_id(self.frame),
                                     pin.LOCAL_WORLD_ALIGNED)
        return cast("FloatArray", J[:3].T @ self.forces(np.array([t]))[0])

    def torque(self, t: float, n: int) -> np.ndarray:
        """Refused: the joint torque depends on ``q`` (:meth:`torque_at`).

        Raises:
            DisturbanceError: always.
        """
        raise DisturbanceError("a tool force's joint torque depends on q; use torque_at(robot, q, t)")

    def check_size(self, n: int) -> None:
        """Any plant: the force maps through its Jacobian."""

    def measure(self, t: float, n: int) -> np.ndarray:
        """Refused: a tool force is not measurable.

        Raises:
            DisturbanceError: always.
        """
        raise DisturbanceError("a tool force is not measurable here; feed forward joint torques only")

    def bound(self, n: int) -> float:
        """A bound of ``||F(t)||_2`` [N] (the torque's depends on the pose)."""
        force = cast("TremorSignal", self.force).bound() if self._signal else cast("FloatArray", self.force)
        return float(np.linalg.norm(force))


@dataclass
class ToolTremor(ToolForce):
    """Hand tremor as a force [N] at a frame of the tool: a tool force that is a 3-axis tremor signal.

    A :class:`ToolForce` whose force is a :class:`lapgrasp.tremor.TremorSignal` of 3 components.

    Attributes:
        force: The tremor, a :class:`lapgrasp.tremor.TremorSignal` of 3 components [N] (world x, y, z).
        frame: The frame it acts at (default ``tip``).
    """

    TOML_TYPE = "tool-tremor"
    KEYS = {"frame": ToolForce.KEYS["frame"]} | TremorSignal.KEYS

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> ToolTremor:
        """The tool tremor a scenario's table describes (3 axes, whatever the plant).

        The arguments and errors are :meth:`lapgrasp.schema.Declared.from_table`'s; ``n`` is unused (the force
        has 3 components whatever the plant).
        """
        kwargs = read_keys(section or cls.SECTION, cls.KEYS, table, 3)
        return cls(TremorSignal.from_keys(section or cls.SECTION, kwargs), kwargs["frame"])


def disturbances() -> dict[str, type[Disturbance]]:
    """Every disturbance a scenario can name, by its ``TOML_TYPE`` (:func:`lapgrasp.schema.registry`)."""
    return registry(Disturbance)  # type: ignore[type-abstract]  # only its subclasses are read (python/mypy#4717)

