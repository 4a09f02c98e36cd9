"""The plant's components: every file of this package that gives the loop a ``force`` and a ``rate``.

Found, not listed: a new component is one new file, which the closed loop runs with no edit
(:func:`lapgrasp.loop.components.register_components` hands each file's arithmetic to both back-ends).
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from ..loop.components import register_components
from .base import Component

#: The files of this package that are not components.
_NOT_COMPONENTS = frozenset({"base", "registry"})
#: Every component file, imported, by its name.
COMPONENT_FILES = {info.name: importlib.import_module(f"{__package__}.{info.name}")
                   for info in pkgutil.iter_modules([str(Path(__file__).parent)]) if info.name not in _NOT_COMPONENTS}
register_components(COMPONENT_FILES.values())

#: The components a scenario may add, by their table (``[tissue]``): each file's classes that declare a ``SECTION``.
COMPONENT_TABLES: dict[str, type[Component]] = {
    cls.SECTION: cls for module in COMPONENT_FILES.values() for cls in vars(module).values()
    if isinstance(cls, type) and issubclass(cls, Component) and cls.__module__ == module.__name__ and cls.SECTION}
