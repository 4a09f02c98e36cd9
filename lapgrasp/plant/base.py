"""What every plant component is on the Python side: :class:`Component`, and a plant made of them.

A component file under ``lapgrasp/plant/`` holds its class (a :class:`Component`) and its arithmetic, the
``force``/``rate`` pair the loop runs (:mod:`lapgrasp.loop.components`). The class says what the loop needs
of it: its state's size and names and initial value, and its parameters as the flat vector ``pp`` its
arithmetic reads (a study may vary them per point: :meth:`Component.at_point`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..exceptions import SimulationError
from ..schema import Typed, read_keys

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .._typing import FloatArray


class Component(Typed):
    """A part of the plant: a state beside ``(q, v)``, parameters, and a joint torque (its file's ``force``).

    Subclasses are frozen dataclasses, validated when made; :attr:`FILE` names the file whose arithmetic the
    loop runs. One that a scenario may add declares its table (``SECTION``, ``[tissue]``) and its ``KEYS``
    (:class:`lapgrasp.schema.Key`), whose defaults are its fields' (:meth:`from_table`).
    """

    #: The component file (``lapgrasp/plant/<FILE>.py``) whose ``force`` and ``rate`` the loop runs.
    FILE: ClassVar[str]
    #: The keys a study may vary per point (:meth:`at_point`): fields of the dataclass, numbers.
    POINT_KEYS: ClassVar[tuple[str, ...]] = ()
    #: The scenario table that adds it to a run's plant (``""``: not from scenarios).
    SECTION: ClassVar[str] = ""

    @property
    def state_names(self) -> tuple[str, ...]:
        """The names of the component's state, in order (their count is its state's size)."""
        return ()

    def parameters(self) -> FloatArray:
        """The flat vector ``pp`` its arithmetic reads, its layout the file's own (default: none)."""
        return np.zeros(0)

    def initial_state(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """The state at the start of a run from ``(q, v)`` (default zero).

        Args:
            q: Initial position [rad].
            v: Initial velocity [rad/s].
        """
        return np.zeros(len(self.state_names))

    def check(self, n: int, joint_names: Sequence[str]) -> None:
        """Refuse a component that does not fit a plant of ``n`` joints, before any work (default: fits).

        Args:
            n: The plant's joints.
            joint_names: Their names.
        """

    @classmethod
    def from_table(cls, table: Mapping[str, Any], joint_names: Sequence[str]) -> Component:
        """The component a scenario's ``[SECTION]`` table describes, every key read by its kind.

        Args:
            table: The table read.
            joint_names: The plant's joints.

        Raises:
            ScenarioError: an unknown key, or a value of the wrong kind.
        """
        return cls(**read_keys(cls.SECTION, cls.KEYS, table, len(joint_names)))

    def resolve(self, joint_names: Sequence[str]) -> Component:
        """The component checked for a plant with joints ``joint_names``, with what it needs of them (default: itself).

        Args:
            joint_names: The plant's joints.
        """
        self.check(len(joint_names), joint_names)
        return self

    def plant_theta(self, theta: FloatArray, n: int) -> FloatArray:
        """The plant model's parameters as this component leaves them (default: unchanged).

        ``theta`` is :func:`lapgrasp.codegen.inertial_parameters`' vector: the bodies', then the armature per
        joint (its last ``n``). A transmission takes its joints' armature off: the rotors are its motors.

        Args:
            theta: The plant's parameters.
            n: The plant's joints.
        """
        return theta

    def at_point(self, values: Mapping[str, Any]) -> Component:
        """The component with a point's values of :attr:`POINT_KEYS`, validated as a new one is.

        Args:
            values: Per-point values, by key.
        """
        unknown = sorted(set(values) - set(self.POINT_KEYS))
        if unknown:
            raise SimulationError(f"{type(self).__name__} varies {', '.join(self.POINT_KEYS) or 'nothing'} per "
                                  f"point, not {', '.join(unknown)}")
        return dataclasses.replace(self, **values)  # type: ignore[type-var]

    def describe(self) -> str:
        """One line: the class and its fields' values."""
        def show(value: Any) -> str:
            return np.array2string(np.asarray(value), precision=4) if np.ndim(value) else f"{value:g}" \
                if isinstance(value, float) else str(value)
        fields = ", ".join(f"{f.name}={show(getattr(self, f.name))}" for f in dataclasses.fields(self))  # type: ignore[arg-type]
        return f"{type(self).__name__}({fields})"

    def slot(self) -> tuple[str, int, int]:
        """``(file, state size, parameter count)``: what the loop is built for (:class:`lapgrasp.loop.Variant`)."""
        return self.FILE, len(self.state_names), int(self.parameters().size)


def plant_slots(components: Sequence[Component]) -> tuple[tuple[str, int, int], ...]:
    """The plant as the loop is built for it: each component's :meth:`~Component.slot`, in order.

    Args:
        components: The plant's components, the rigid body first.
    """
    return tuple(c.slot() for c in components)


def plant_parameters(components: Sequence[Component]) -> FloatArray:
    """The components' parameters, slot by slot: one point's ``pp``.

    Args:
        components: The plant's components.
    """
    return np.concatenate([c.parameters() for c in components]) if components else np.zeros(0)


def plant_state(components: Sequence[Component], q: FloatArray, v: FloatArray) -> FloatArray:
    """The components' initial state, slot by slot: one point's ``x``.

    Args:
        components: The plant's components.
        q: Initial position [rad].
        v: Initial velocity [rad/s].
    """
    parts = [c.initial_state(q, v) for c in components]
    return np.concatenate(parts) if parts else np.zeros(0)


def plant_state_names(components: Sequence[Component]) -> tuple[str, ...]:
    """Every component's state names, each as ``<file>.<name>``, slot by slot.

    Args:
        components: The plant's components.
    """
    return tuple(f"{c.FILE}.{name}" for c in components for name in c.state_names)
