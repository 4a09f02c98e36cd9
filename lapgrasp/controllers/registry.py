"""The laws: every file of this package that defines a :class:`~lapgrasp.controllers.base.Controller`.

Found, not listed: a new law is one new file, and :data:`CONTROLLERS` (the
scenario reader, its checks, the generated schema, studies, the meta-test) and
the closed loop (:func:`lapgrasp.loop.register_laws`, which hands each file's
arithmetic to both back-ends) follow with no edit.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from ..loop import register_laws
from ..schema import registry
from .base import Controller

#: The files of this package that are not laws.
_NOT_LAWS = frozenset({"base", "registry"})
#: Every law file, imported, by its name.
LAW_FILES = {info.name: importlib.import_module(f"{__package__}.{info.name}")
             for info in pkgutil.iter_modules([str(Path(__file__).parent)]) if info.name not in _NOT_LAWS}
# the loop runs each file's arithmetic: handed over here, so the loop imports no law file itself
register_laws(LAW_FILES.values())

#: Every law a scenario can name, by its ``TOML_TYPE``: the classes the law files define.
CONTROLLERS: dict[str, type[Controller]] = registry(Controller)
