"""Every error and warning lapgrasp defines lives in lapgrasp.exceptions, is exported, and shadows nothing."""

from __future__ import annotations

import builtins
import importlib
import inspect
import pkgutil

import lapgrasp
from lapgrasp import exceptions


def _modules():
    for info in pkgutil.walk_packages(lapgrasp.__path__, "lapgrasp."):
        # importing a __main__ runs a command line (lapgrasp's, the viewer's)
        if info.name.rpartition(".")[2] != "__main__":
            yield importlib.import_module(info.name)


def test_every_error_and_warning_class_is_defined_in_exceptions_and_exported():
    defined_elsewhere = []
    for module in _modules():
        for name, obj in vars(module).items():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module.__name__ \
                    and module is not exceptions:
                defined_elsewhere.append(f"{module.__name__}.{name}")
    assert defined_elsewhere == [], "move these into lapgrasp/exceptions.py"
    ours = [c for c in vars(exceptions).values()
            if inspect.isclass(c) and issubclass(c, BaseException) and c.__module__ == "lapgrasp.exceptions"]
    assert len(ours) >= 25
    for cls in ours:
        assert getattr(lapgrasp, cls.__name__, None) is cls and cls.__name__ in lapgrasp.__all__, cls.__name__
        assert not hasattr(builtins, cls.__name__), f"{cls.__name__} shadows a built-in"
        assert issubclass(cls, (lapgrasp.LapgraspError, lapgrasp.LapgraspWarning)), cls.__name__


