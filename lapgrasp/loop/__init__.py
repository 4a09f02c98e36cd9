"""The closed loop (:mod:`lapgrasp.loop.core`, written once) and its back-ends, re-exported.

:func:`bind` gives a :class:`BoundLoop`; :func:`run` runs it on the loop built for the run's law and
:class:`LoopOptions`: compiled (:mod:`~lapgrasp.loop.compiled`) or as Python on Pinocchio
(:mod:`~lapgrasp.loop.reference`); options, law files, inputs, metrics: ``options``, ``laws``, ``abi``, ``metrics``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..exceptions import LoopError
from . import core, laws
from .abi import BoundLoop, Points, Shared, run
from .compiled import bind, compiled_loop, default_tool_frame, no_kinematics
from .laws import law_index, law_module
from .metrics import TASK_METRICS, finish_metrics, metrics_of, rejection_times
from .options import ANTI_WINDUP, BACKENDS, INTEGRATORS, LoopOptions, Variant
from .reference import reference_control, reference_dynamics, reference_loop, symmetric_from_upper

if TYPE_CHECKING:
    from collections.abc import Iterable
    from types import ModuleType

LAWS: tuple[str, ...] = laws.LAWS  #: every law the loop runs, by file name (register_laws updates it)


def register_laws(modules: Iterable[ModuleType]) -> None:
    """Hand the law files among ``modules`` to the loop (:func:`lapgrasp.loop.laws.register_laws`); update :data:`LAWS`.

    Args:
        modules: Modules, the law files among them (those with ``acceleration``, ``command`` and ``rate``).
    """
    global LAWS
    laws.register_laws(modules)
    LAWS = laws.LAWS


__all__ = ["ANTI_WINDUP", "BACKENDS", "INTEGRATORS", "LAWS", "TASK_METRICS", "BoundLoop", "LoopError", "LoopOptions",
           "Points", "Shared", "Variant", "bind", "compiled_loop", "core", "default_tool_frame", "finish_metrics",
           "law_index", "law_module", "metrics_of", "no_kinematics", "reference_control", "reference_dynamics",
           "reference_loop", "register_laws", "rejection_times", "run", "symmetric_from_upper"]
