"""Exceptions raised by lapgrasp.

Every exception derives from :class:`LapgraspError` and from the built-in that
fits, so ``except ValueError`` works as well as ``except LapgraspError``.
Messages are one line, name the problem and, where there is one, the fix.
"""

from __future__ import annotations

from collections.abc import Iterable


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

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind = kind
        self.name = name
        self.valid = list(valid)
        super().__init__(f"unknown {kind} {name!r}; valid names: {', '.join(self.valid) or '(none)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class JointNotFound(NameNotFound):
    """A joint name that the model does not have."""

    def __init__(self, name: str, valid: Iterable[str]):
        super().__init__("joint", name, valid)


class FrameNotFound(NameNotFound):
    """A frame name that the model does not have."""

    def __init__(self, name: str, valid: Iterable[str]):
        super().__init__("frame", name, valid)


class LimitExceeded(LapgraspError, ValueError):
    """A request beyond one of lapgrasp's resource limits (:mod:`lapgrasp.limits`).

    Attributes:
        limit: The limit's name (``max_steps``, ``max_points``, ``max_joints``).
        value: What was asked for.
        maximum: The limit in force.
    """

    def __init__(self, message: str, limit: str, value: float, maximum: float):
        self.limit = limit
        self.value = value
        self.maximum = maximum
        super().__init__(message)


class OutputError(LapgraspError, ValueError):
    """An output path that cannot be written, or would overwrite an input."""


class LapgraspWarning(UserWarning):
    """Base class of every warning lapgrasp issues."""


class UntrustedDescriptionWarning(LapgraspWarning):
    """A xacro file from outside lapgrasp and the working directory: xacro runs it as code."""
