"""The closed loop's options, declared and validated once, and the variant of the loop a run compiles.

:class:`LoopOptions` is what a caller chooses, read by the loop at run time (:func:`options_tuple`);
:class:`Variant` is what a run's loop is built for: the law and the sizes that the compiled back-end folds
into its code as constants (:data:`VARIANT_NAMES`, read by :mod:`lapgrasp.loop.core`), one compile per
(model geometry, law).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import show
from ..exceptions import LoopError
from . import core, laws
from .components import MAX_COMPONENTS, component_module, sense_slot
from .laws import LAW_FLAGS, law_module
from .layout import RECORD, offsets

if TYPE_CHECKING:
    from collections.abc import Collection

BACKENDS = ("compiled", "reference")
INTEGRATORS = {"euler": core.EULER, "rk4": core.RK4}
ANTI_WINDUP = {None: core.AW_NONE, "conditional": core.AW_CONDITIONAL, "back-calculation": core.AW_BACK_CALCULATION}


@dataclass(frozen=True)
class LoopOptions:
    """Every option of the closed loop, declared once.

    Attributes:
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        ratio: 0 for continuous-time control, else the controller's period in plant steps.
        saturate: Clip the command at the effort limits.
        anti_windup: ``None``, ``"conditional"`` or ``"back-calculation"`` (needs ``saturate`` and a state).
        feedforward: Subtract the measured disturbance from the command.
        tool_force: The disturbance is a world force [N] at the tool frame, felt through ``J(q)^T``.
        backend: ``"compiled"`` or ``"reference"``.
    """

    integrator: str = "rk4"
    ratio: int = 0
    saturate: bool = False
    anti_windup: str | None = None
    feedforward: bool = False
    tool_force: bool = False
    backend: str = "compiled"

    def validate(self, law: str | None = None) -> LoopOptions:
        """Raise :class:`~lapgrasp.exceptions.LoopError` naming the first option that does not fit; return ``self``.

        Args:
            law: The law file the options run with (``"pd"``, ``"integral"``, ...): anti-windup needs one
                whose state integrates the error (one that gives ``torque_per_state``). ``None`` checks the
                options alone, and refuses anti-windup.
        """
        _choice("integrator", self.integrator, INTEGRATORS)
        if isinstance(self.ratio, bool) or not isinstance(self.ratio, int) or self.ratio < 0:
            raise LoopError(f"the control ratio must be a whole number of plant steps >= 0, got {show(self.ratio)}")
        if self.anti_windup is not None:
            _choice("anti_windup", self.anti_windup, [m for m in ANTI_WINDUP if m], "(or None)")
            integral = [name for name in laws.LAWS if hasattr(law_module(name), "torque_per_state")]
            if not self.saturate or law not in integral:
                raise LoopError(f"anti_windup needs saturate=True and an integral law ({', '.join(integral)}); "
                                f"got saturate={self.saturate} and law {law!r}")
        _choice("backend", self.backend, BACKENDS)
        for name in ("saturate", "feedforward", "tool_force"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise LoopError(f"{name} must be True or False, got {show(getattr(self, name))}")
        return self


def _choice(option: str, value: Any, choices: Collection[str], tail: str = "") -> None:
    """Refuse ``value`` unless it is one of the names ``choices``, in the one message every path gives."""
    if not isinstance(value, str) or value not in choices:
        raise LoopError(f"{option} {show(value)} is unknown; choose one of {', '.join(choices)}"
                        + (f" {tail}" if tail else ""))


#: The plant components' columns in ``x`` and ``pp``, per slot and the end of the last (core.py's ``PC<i>_X``).
_SLOT_NAMES = tuple(f"PC{i}_{what}" for what in "XP" for i in range(MAX_COMPONENTS + 1))
#: The constants a loop is built for (:meth:`Variant.constants`), each a global that core.py reads.
VARIANT_NAMES = (*LAW_FLAGS, "N", "NZ", "N_FRAMES", "TASK_ROWS", "NX", "N_COMPONENTS", "COMMAND_AT_JOINTS",
                 "SENSE_SLOT",
                 *_SLOT_NAMES, *(f"R_{name.upper()}" for name, _ in RECORD))


@dataclass(frozen=True)
class Variant:
    """What one build of the loop is for: the law, the plant's components and the sizes. One compile per variant.

    The options are not here: they are run-time inputs (:func:`options_tuple`), as is everything a study
    varies per point (gains, limits, the models' parameters, the law's parameters, the sinusoid's amplitude
    and frequency, the disturbance's scale, the initial state), the number of steps, the step, the control
    ratio, the band and the payload's sample. Folding the options too made one compile per combination: 42
    per law on Section 5 for the differential test, 19 minutes of it cold, for branches that cost nothing
    measurable at run time.

    Attributes:
        law: The law file's name.
        n: The number of joints.
        nz: The size of the law's state.
        components: The plant's components in slot order, each ``(file name, state size, parameter count)``
            (:mod:`lapgrasp.loop.components`), the rigid body's first; none for a law evaluated alone
            (:func:`lapgrasp.loop.reference_control`).
    """

    law: str
    n: int
    nz: int
    components: tuple[tuple[str, int, int], ...] = ()

    @property
    def nx(self) -> int:
        """The size of the plant components' state."""
        return sum(c[1] for c in self.components)

    def constants(self) -> dict[str, bool | int]:
        """The globals core.py reads for this variant (:data:`VARIANT_NAMES`), by name."""
        module = law_module(self.law)
        task = bool(module.USES_TASK)
        out: dict[str, bool | int] = {flag: bool(getattr(module, flag)) for flag in LAW_FLAGS}
        out |= {"N": self.n, "NZ": self.nz, "N_FRAMES": len(module.FRAMES) if task else 0,
                "TASK_ROWS": int(module.ROWS) if task else 0, "NX": self.nx, "N_COMPONENTS": len(self.components),
                "COMMAND_AT_JOINTS": not any(getattr(component_module(c[0]), "TAKES_COMMAND", False)
                                             for c in self.components),
                "SENSE_SLOT": sense_slot(self.components)}
        x = p = 0
        for i in range(MAX_COMPONENTS + 1):  # the slots past the last component start (and end) at its end
            out[f"PC{i}_X"], out[f"PC{i}_P"] = x, p
            if i < len(self.components):
                x, p = x + self.components[i][1], p + self.components[i][2]
        return out | offsets(self.n, self.nz, task=task, nx=self.nx)  # the record's columns (lapgrasp.loop.layout)


def options_tuple(options: LoopOptions, *, sinusoid: bool, record: bool) -> tuple[int, int, int, int, int, int, int]:
    """The options as :mod:`lapgrasp.loop.core` reads them at run time (its ``O_*`` slots), whole numbers.

    Args:
        options: The loop's options, validated.
        sinusoid: The reference is a sinusoid evaluated in the loop.
        record: The run records every sample.
    """
    return (INTEGRATORS[options.integrator], int(options.saturate), ANTI_WINDUP[options.anti_windup],
            int(options.feedforward), int(options.tool_force), int(sinusoid), int(record))
