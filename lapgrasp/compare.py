"""Deprecated: moved to :mod:`lapgrasp.experiments.compare` (the old name imports, with a warning, for one release)."""

from ._moved import alias

alias(__name__)
