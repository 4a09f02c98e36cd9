"""Deprecated: moved to :mod:`lapgrasp.viewer.server` (the old name imports, with a warning, for one release)."""

from ._moved import alias

alias(__name__)
