"""The plant's component files the loop runs, by name, as :mod:`lapgrasp.plant` hands them over.

A plant is its rigid-body dynamics (``p_aba``) driven by the sum of its components' joint torques. A
component file (:mod:`lapgrasp.plant.rigid` gives the interface) has two functions, plain Python that
numba compiles and the reference back-end runs as written:

- ``force(q, v, x, pp, u, tau)`` adds its joint torque [N m] to ``tau`` at the state ``(q, v)`` and its own
  state ``x``, with its parameters ``pp`` (per point: a study varies them), under the command ``u``;
- ``rate(q, v, x, pp, u, xdot)`` writes the rate of ``x``; the loop integrates ``x`` beside ``q`` and ``v``
  with the run's integrator.

and the flag ``TAKES_COMMAND``: the command drives this component (a transmission's motors), not the joints
directly (without one that does, the loop adds the command to the joint torque itself); optionally
``sense(q, v, x, pp, qs, vs)``, the joint state the controller measures (a transmission's motor encoders:
``q = C theta``), for one component of a plant at most. A run's plant is up to
:data:`MAX_COMPONENTS` components; each takes a slot (``pc0_force``, ``pc0_rate``, ...) of
:mod:`lapgrasp.loop.core`, with its columns of ``x`` and ``pp`` folded as constants.
"""

from __future__ import annotations

import types
from typing import TYPE_CHECKING

from ..exceptions import LoopError
from .laws import functions_fingerprint

if TYPE_CHECKING:
    from collections.abc import Iterable

    from .._typing import FloatArray

#: The functions every component file gives, each bound in the loop's slot ``i`` as ``pc<i>_<name>``.
COMPONENT_FUNCTIONS = ("force", "rate")
#: The function a component that senses the joint state gives (bound as ``pc<i>_sense``; others get a no-op).
SENSE_FUNCTION = "sense"
#: The flags of a component file, constants of the loop compiled for it.
COMPONENT_FLAGS = ("TAKES_COMMAND",)
#: The components one plant holds at most (the rigid body, a transmission, a contact): core.py's slots.
MAX_COMPONENTS = 3

_COMPONENT_MODULES: dict[str, types.ModuleType] = {}
#: Every component the loop runs, by file name.
COMPONENTS: tuple[str, ...] = ()


def register_components(modules: Iterable[types.ModuleType]) -> None:
    """Run the component files among ``modules`` (those with ``force`` and ``rate``), each by its file's name.

    Args:
        modules: Modules, the component files among them.
    """
    global COMPONENTS
    for module in modules:
        if all(callable(getattr(module, f, None)) for f in COMPONENT_FUNCTIONS):
            _COMPONENT_MODULES[module.__name__.rpartition(".")[2]] = module
    COMPONENTS = tuple(sorted(_COMPONENT_MODULES))


def component_module(name: str) -> types.ModuleType:
    """The component file ``lapgrasp.plant.<name>``, as registered (:func:`register_components`).

    Args:
        name: The file's name under ``lapgrasp/plant/``.
    """
    if name not in _COMPONENT_MODULES:
        raise LoopError(f"no plant component file {name!r} under lapgrasp/plant/; components: "
                        f"{', '.join(COMPONENTS) or 'none registered (import lapgrasp.plant)'}")
    return _COMPONENT_MODULES[name]


def slot_functions(slot: int, name: str) -> dict[str, types.FunctionType]:
    """The functions of component ``name`` by the names slot ``slot`` binds them as (``pc0_force``, ...).

    Args:
        slot: The component's slot, ``0 <= slot <`` :data:`MAX_COMPONENTS`.
        name: The component file's name.
    """
    module = component_module(name)
    wanted = COMPONENT_FUNCTIONS + ((SENSE_FUNCTION,) if callable(getattr(module, SENSE_FUNCTION, None)) else ())
    return {f"pc{slot}_{f}": getattr(module, f) for f in wanted}


def sense_slot(components: tuple[tuple[str, int, int], ...]) -> int:
    """The slot whose component senses the joint state the controller measures, or -1 (the joints themselves).

    Args:
        components: ``(file name, state size, parameter count)`` per component, in slot order.
    """
    slots = [i for i, c in enumerate(components) if callable(getattr(component_module(c[0]), SENSE_FUNCTION, None))]
    return slots[0] if slots else -1


def component_fingerprint(name: str) -> str:
    """A hash of what component ``name`` puts into a compiled loop (:func:`~lapgrasp.loop.laws.functions_fingerprint`).

    Args:
        name: The component file's name.
    """
    module = component_module(name)
    return functions_fingerprint(module.__name__, slot_functions(0, name),
                                 {flag: getattr(module, flag, False) for flag in COMPONENT_FLAGS})


def check_plant(components: tuple[tuple[str, int, int], ...]) -> None:
    """Refuse a plant the loop cannot run: too many components, or more than one taking the command.

    Args:
        components: ``(file name, state size, parameter count)`` per component, in slot order.
    """
    if not 1 <= len(components) <= MAX_COMPONENTS:
        raise LoopError(f"a plant holds 1 to {MAX_COMPONENTS} components (the rigid body first); got "
                        f"{len(components)}: {', '.join(c[0] for c in components) or 'none'}")
    files = [c[0] for c in components]
    twice = sorted({f for f in files if files.count(f) > 1})
    if twice:
        raise LoopError(f"a plant holds one component of each file; {', '.join(twice)} is given twice: merge them "
                        "(a transmission covers several joints)")
    for flag, what in (("TAKES_COMMAND", "the command drives one component at most"),
                       (SENSE_FUNCTION, "one component at most senses the joints")):
        which = [c[0] for c in components if getattr(component_module(c[0]), flag, False)]
        if len(which) > 1:
            raise LoopError(f"{what}; {', '.join(which)} all do: keep one")


def nothing(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, a: FloatArray, b: FloatArray) -> None:
    """An empty slot's ``force``, ``rate`` and ``sense`` (all three take six arrays): never called.

    core.py checks ``N_COMPONENTS``, the slot's state size and ``SENSE_SLOT`` first; it is bound so that every
    name core.py reads has a function of the same type.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The component's state.
        pp: Its parameters.
        a: The command, or the measured position.
        b: The torque, the state's rate, or the measured velocity; untouched.
    """
