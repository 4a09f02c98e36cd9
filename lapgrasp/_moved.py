"""What moved, and still works for one release with a :class:`DeprecationWarning`.

Old module names, and keyword-only arguments (booleans, mostly) given by position as before this release.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
import warnings
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

_P = ParamSpec("_P")
_R = TypeVar("_R")

#: Each moved module's old name and its new one.
MOVED = {
    "lapgrasp.paper": "lapgrasp.experiments.paper",
    "lapgrasp.compare": "lapgrasp.experiments.compare",
    "lapgrasp.compare_payload": "lapgrasp.experiments.compare_payload",
    "lapgrasp.compare_trocar": "lapgrasp.experiments.compare_trocar",
    "lapgrasp.report": "lapgrasp.experiments.report",
    "lapgrasp.viewer_server": "lapgrasp.viewer.server",
}


def alias(old: str) -> None:
    """Make the module ``old`` the module it moved to, warning once per import.

    Args:
        old: The old module's name, a key of :data:`MOVED` (its shim passes ``__name__``).
    """
    new = MOVED[old]
    warnings.warn(f"{old} is now {new}; import it from there (the old name goes in the next release)",
                  DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)


def keywords_were_positional(function: Callable[_P, _R]) -> Callable[_P, _R]:
    """Accept, for one release, ``function``'s keyword-only arguments given by position, as before, with a warning.

    Its keyword-only arguments (booleans and the options after them) were positional, in this order; a call
    that still passes them so gets them by name and a :class:`DeprecationWarning` naming them.

    Args:
        function: A function (or method) whose former positional arguments are keyword-only now.
    """
    parameters = inspect.signature(function).parameters.values()
    positional = sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in parameters)
    keyword_only = [p.name for p in parameters if p.kind is p.KEYWORD_ONLY]

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        extra = args[positional:]
        if extra and len(extra) <= len(keyword_only):
            names = keyword_only[:len(extra)]
            warnings.warn(f"{function.__qualname__}(): pass {', '.join(names)} by keyword (by position they go "
                          "in the next release)", DeprecationWarning, stacklevel=2)
            kwargs.update(zip(names, extra, strict=True))
            args = args[:positional]
        return function(*args, **kwargs)

    return wrapper  # the same signature: functools.wraps keeps it for inspect and help()
