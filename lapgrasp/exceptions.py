"""Exceptions raised by lapgrasp.

Every exception derives from :class:`LapgraspError` and from the built-in that
fits, so ``except ValueError`` works as well as ``except LapgraspError``.
Messages are one line, name the problem and, where there is one, the fix.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # pragma: no cover
    from ._typing import ArrayLike, FloatArray


class LapgraspError(Exception):
    """Base class of every error lapgrasp raises on purpose."""


class DescriptionError(LapgraspError, ValueError):
    """A robot description (xacro, URDF, robot name) cannot be used."""


class DescriptionNotFound(DescriptionError, FileNotFoundError):
    """A description file or robot name does not exist."""


class ModelError(LapgraspError, ValueError):
    """A model, its dimensions or its configuration are inconsistent."""


class NameNotFound(LapgraspError, KeyError):
    """A joint or frame name that the model does not have.

    Attributes:
        kind: What was looked up ("joint", "frame", "xacro argument", ...).
        name: The name asked for.
        valid: The names that exist.
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = list(valid)
        super().__init__(f"unknown {kind} {name!r}; valid names: {', '.join(self.valid) or '(none)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class JointNotFound(NameNotFound):
    """A joint name that the model does not have.

    Args:
        name: The name asked for.
        valid: The joint names that exist.
    """

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__("joint", name, valid)


class FrameNotFound(NameNotFound):
    """A frame name that the model does not have.

    Args:
        name: The name asked for.
        valid: The frame names that exist.
    """

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__("frame", name, valid)


class LimitExceeded(LapgraspError, ValueError):
    """A request beyond one of lapgrasp's resource limits (:mod:`lapgrasp.limits`).

    Args:
        message: What was asked, the limit and how to raise it, on one line.

    Attributes:
        limit: The limit's name (``max_steps``, ``max_points``, ``max_joints``).
        value: What was asked for.
        maximum: The limit in force.
    """

    def __init__(self, message: str, limit: str, value: float, maximum: float) -> None:
        self.limit = limit
        self.value = value
        self.maximum = maximum
        super().__init__(message)


class LoopError(LapgraspError, ValueError):
    """Closed-loop options that do not exist or do not fit together (:class:`lapgrasp.loop.LoopOptions`).

    The same class and message come from ``simulate``, ``simulate_batch``, a controller, a scenario or a study.
    """


class MissingExtra(LapgraspError, ImportError):
    """A feature whose optional dependencies are not installed; the message names the ``pip install``.

    Args:
        message: The line naming the ``pip install``.

    Attributes:
        extra: The extra that brings them (``viewer``, ``studies``, ``tune``).
    """

    def __init__(self, message: str, extra: str = "") -> None:
        self.extra = extra
        super().__init__(message)

    def __reduce__(self) -> tuple[type[MissingExtra], tuple[str, str]]:  # to a Dask worker with its extra
        return type(self), (str(self), self.extra)


class OutputError(LapgraspError, ValueError):
    """An output path that cannot be written, or would overwrite an input."""


class LapgraspWarning(UserWarning):
    """Base class of every warning lapgrasp issues."""


class ReferenceFallbackWarning(LapgraspWarning):
    """A model the compiled back-end cannot run: it runs on the reference back-end instead.

    The model has a joint the generated dynamics do not cover.
    """


class UntrustedDescriptionWarning(LapgraspWarning):
    """A xacro file from outside lapgrasp and the working directory: xacro runs it as code."""


class UnsupportedJoint(ModelError):
    """A joint type that lapgrasp's generated dynamics do not cover.

    Attributes:
        joint: The joint's name.
        kind: Pinocchio's short name of its type (``JointModelFreeFlyer``...).

    Args:
        reason: Why it is not covered, when there is more to say.
    """

    def __init__(self, joint: str, kind: str, reason: str = "") -> None:
        self.joint = joint
        self.kind = kind
        detail = f": {reason}" if reason else ""
        super().__init__(
            f"joint {joint!r} is a {kind}, which generated dynamics do not support{detail}; supported: revolute "
            "and prismatic joints about any axis, continuous (unbounded revolute) joints, fixed joints and mimic "
            "joints of revolute or prismatic ones"
        )


class CodegenMismatch(ModelError):
    """Generated dynamics that differ from Pinocchio's on a sampled state.

    Attributes:
        function: The generated function ("rnea", "crba", ...).
        state: The inputs it was evaluated at, by name (``q``, ``v``...).
        expected, actual: Pinocchio's result and the generated one.
        error: ``|actual - expected| / |expected|`` (with an absolute floor).
        tolerance: Its bound.
    """

    def __init__(self, function: str, state: dict[str, FloatArray], expected: ArrayLike, actual: ArrayLike,
                 error: float, tolerance: float) -> None:
        self.function = function
        self.state = state
        self.expected = expected
        self.actual = actual
        self.error = error
        self.tolerance = tolerance
        inputs = ", ".join(f"{k} = {list(map(float, v))}" for k, v in state.items())
        super().__init__(
            f"generated {function} differs from Pinocchio's by {error:.3g} (relative; tolerance {tolerance:.1g}) "
            f"at {inputs}: Pinocchio {_numbers(expected)}, generated {_numbers(actual)}"
        )


def _numbers(x: ArrayLike) -> str:
    try:
        import numpy as np

        flat = np.asarray(x, dtype=float).ravel()  # one line, row-major for a matrix
        return np.array2string(flat, precision=17, separator=", ", max_line_width=10**9, threshold=10**6)
    except Exception:  # pragma: no cover - only for printing
        return repr(x)


class ControllerError(LapgraspError, ValueError):
    """Gains or options a controller cannot be built with."""


class UnstableGainsWarning(LapgraspWarning):
    """Gains that break Routh-Hurwitz, accepted because the caller allowed it."""


class AdaptationRateWarning(LapgraspWarning):
    """A whitened adaptation gain asked for a rate too fast for its reference's period.

    Issued by :meth:`lapgrasp.controllers.AdaptiveComputedTorque.whitened_gain` (``gamma_rate``) when
    rate x period exceeds ``AVERAGING_LIMIT``: the parameter error then decays more slowly than the rate.
    """


class TremorError(LapgraspError, ValueError):
    """A tremor model that cannot be built as asked."""


class StudyError(LapgraspError, ValueError):
    """A study that cannot run as defined, or a results file that does not belong to it."""


class SimulationError(LapgraspError, ValueError):
    """A simulation that cannot start as asked."""


class PartialResult(Protocol):
    """The run a :class:`SimulationDiverged` carries, as far as this module (below the results) names it.

    The simulator gives a :class:`lapgrasp.results.SimulationResult`; narrow to it
    (``isinstance``) to read its arrays with their types.
    """

    @property
    def completed(self) -> bool:
        """False: the run stopped early."""

    @property
    def message(self) -> str:
        """Why it stopped early."""


class SimulationDiverged(LapgraspError, FloatingPointError):
    """The state became non-finite; ``result`` holds the run up to the last finite sample.

    Args:
        message: When it diverged, and what to try.
        result: The run up to the last finite sample (a :class:`lapgrasp.results.SimulationResult`).
    """

    def __init__(self, message: str, result: PartialResult) -> None:
        super().__init__(message)
        self.result = result


class ScenarioError(LapgraspError, ValueError):
    """A scenario file or mapping that cannot be run."""


class CompareError(LapgraspError, ValueError):
    """A comparison that cannot run as asked."""


class ViewerError(LapgraspError, RuntimeError):
    """The viewer cannot start, reach its server, or show what it was given."""


class DisturbanceError(LapgraspError, ValueError):
    """A disturbance that cannot be built as asked."""


class ReferenceSpecError(LapgraspError, ValueError):
    """A reference that cannot be built as asked."""


class UntrustedCache(LapgraspError, ValueError):
    """A cache folder, a file in it or a folder above it that another user could write: lapgrasp will not use it.

    Args:
        message: The problem and the fix, on one line.
        path: The path that failed the check.

    Attributes:
        path: The path that failed the check.
    """

    def __init__(self, message: str, path: str = "") -> None:
        self.path = path
        super().__init__(message)

    def __reduce__(self) -> tuple[type[UntrustedCache], tuple[str, str]]:
        return type(self), (str(self), self.path)


class CacheWarning(LapgraspWarning):
    """The cache could not be written: generated dynamics were compiled, or xacro rendered, for this process only."""


class TuneError(LapgraspError, ValueError):
    """A setting the tuner cannot take: it is shown on the page, never raised out of the server."""


class IdentificationError(LapgraspError, ValueError):
    """A run that cannot identify the parameters: too few samples, not exciting, a bad window or file."""


class PlanError(LapgraspError, ValueError):
    """A task-space path (:mod:`lapgrasp.plan`) that cannot be built as asked, or that leaves its limits.

    The limits are its insertion-depth range and the body (:meth:`lapgrasp.plan.TaskPath.check`).

    Args:
        message: The problem, on one line.

    Attributes:
        time: The first time [s] the path leaves its limits; ``None`` for a path that cannot be built.
        segment: The name of the segment it happens in.
        value: The worst value reached in that excursion [m].
        limit: The limit it crosses [m].
    """

    def __init__(self, message: str, time: float | None = None, segment: str | None = None,
                 value: float | None = None, limit: float | None = None) -> None:
        self.time = time
        self.segment = segment
        self.value = value
        self.limit = limit
        super().__init__(message)

    def __reduce__(self) -> tuple[type[PlanError], tuple[str, float | None, str | None, float | None, float | None]]:
        # across processes with its attributes
        return type(self), (str(self), self.time, self.segment, self.value, self.limit)


class TrocarError(LapgraspError, ValueError):
    """An instrument configuration cannot meet its trocar: no inverse kinematics within the joint limits."""
