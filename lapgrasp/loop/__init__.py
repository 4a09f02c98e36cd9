"""The closed loop (:mod:`lapgrasp.loop.core`, written once) and its back-ends, re-exported.

:func:`bind` gives a :class:`BoundLoop`; :func:`run` runs it on the loop built for the run's law and
:class:`LoopOptions`: compiled (:mod:`~lapgrasp.loop.compiled`) or as Python on Pinocchio
(:mod:`~lapgrasp.loop.reference`); options, law files, inputs, metrics: ``options``, ``laws``, ``abi``, ``metrics``.
"""

from __future__ import annotations

from ..exceptions import LoopError
from . import components, core, laws
from .abi import BoundLoop, Points, Shared, run
from .compiled import bind, compiled_loop, default_tool_frame, no_kinematics
from .laws import law_index, law_module, register_laws
from .layout import RECORD, record_layout, record_width
from .metrics import TASK_METRICS, finish_metrics, metrics_of, rejection_times
from .options import ANTI_WINDUP, BACKENDS, INTEGRATORS, LoopOptions, Variant
from .reference import reference_control, reference_dynamics, reference_loop, symmetric_from_upper


def __getattr__(name: str) -> tuple[str, ...]:
    """``LAWS``: every law the loop runs, by file name, as :func:`register_laws` last left it."""
    if name == "LAWS":
        return laws.LAWS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ANTI_WINDUP", "BACKENDS", "INTEGRATORS", "LAWS", "RECORD", "TASK_METRICS", "BoundLoop", "LoopError",
           "LoopOptions", "Points", "Shared", "Variant", "bind", "compiled_loop", "components", "core",
           "default_tool_frame", "finish_metrics", "law_index", "law_module", "metrics_of", "no_kinematics",
           "record_layout", "record_width", "reference_control", "reference_dynamics", "reference_loop",
           "register_laws", "rejection_times", "run", "symmetric_from_upper"]
