"""Every public function documents its arguments (as python-control's ``test_docstrings`` checks its own).

Public: a name in a public module's ``__all__`` (a module whose name has no leading underscore), or, in a module
without ``__all__``, every name without a leading underscore that the module defines; and the public methods of
such a class. A parameter is documented when it names an entry of the docstring's Google-style ``Args:`` (or
``Attributes:``, for a class's fields) section: ``name: ...``, ``name (type): ...``, or one entry for several,
``q0, v0: ...``. An override may rest on the method it overrides, and a law file's function on the law
interface's (``lapgrasp.controllers.pd``). A class's constructor parameters may be
documented by the class or by ``__init__``. ``self``, ``cls``, ``*args`` and ``**kwargs`` need no entry.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import lapgrasp

SECTIONS = ("Args", "Arguments", "Keyword Args", "Keyword Arguments", "Attributes", "Parameters")
HEADER = re.compile(rf"^(\s*)({'|'.join(SECTIONS)}):\s*$")
ENTRY = re.compile(r"^([*\w]+(?:\s*,\s*[*\w]+)*)\s*(?:\([^)]*\))?\s*:")


def documented(doc: str | None) -> set[str]:
    """The names the docstring's argument sections give entries to."""
    names: set[str] = set()
    lines = inspect.cleandoc(doc or "").splitlines()
    i = 0
    while i < len(lines):
        header = HEADER.match(lines[i])
        i += 1
        if not header:
            continue
        indent = None
        while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(header[1])):
            line = lines[i]
            i += 1
            if not line.strip():
                continue
            depth = len(line) - len(line.lstrip())
            indent = depth if indent is None else indent
            if depth == indent and (entry := ENTRY.match(line.strip())):
                names.update(name.strip().lstrip("*") for name in entry[1].split(","))
    return names


def parameters(function) -> list[str]:
    """The parameters a caller names: all but self, cls, *args and **kwargs."""
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):  # a builtin or an extension function
        return []
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [p.name for p in signature.parameters.values() if p.name not in ("self", "cls") and p.kind not in skip]


def public_modules() -> list[str]:
    """lapgrasp and every submodule without a leading underscore in its name."""
    names = ["lapgrasp"]
    for info in pkgutil.walk_packages(lapgrasp.__path__, "lapgrasp."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return names


def own(obj, module) -> bool:
    """Whether lapgrasp defines it (not numpy, not the standard library)."""
    return (getattr(obj, "__module__", "") or "").startswith("lapgrasp")


def callables() -> dict[str, tuple[object, set[str]]]:
    """Every public function and method, with the names its docstrings document."""
    found: dict[str, tuple[object, set[str]]] = {}
    for name in public_modules():
        module = importlib.import_module(name)
        exported = getattr(module, "__all__", None)
        for attr in exported if exported is not None else [a for a in vars(module) if not a.startswith("_")]:
            obj = getattr(module, attr)
            if not own(obj, module) or (exported is None and getattr(obj, "__module__", None) != name):
                continue
            where = f"{obj.__module__}.{obj.__qualname__}" if hasattr(obj, "__qualname__") else f"{name}.{attr}"
            if inspect.isfunction(obj):
                found[where] = (obj, documented(obj.__doc__) | interface(name, attr))
            elif inspect.isclass(obj):
                found.update(members(obj, where))
    return found


def interface(module: str, name: str) -> set[str]:
    """What the law interface documents for a law file's function (``lapgrasp.controllers.pd``'s entries).

    The interface's arguments are documented once, in ``pd.py``; each other law documents those it uses.
    """
    from lapgrasp.loop import LAWS

    law = module.rpartition(".")[2]
    if module.rpartition(".")[0] != "lapgrasp.controllers" or law not in LAWS or law == "pd":
        return set()
    pd = importlib.import_module("lapgrasp.controllers.pd")
    return documented(getattr(getattr(pd, name, None), "__doc__", None))


def members(cls: type, where: str) -> dict[str, tuple[object, set[str]]]:
    """A class's constructor and public methods (its own, not inherited from outside lapgrasp)."""
    found: dict[str, tuple[object, set[str]]] = {}
    init = cls.__dict__.get("__init__")
    if init is not None or "__dataclass_fields__" in cls.__dict__ or hasattr(cls, "_fields"):
        constructor = init if inspect.isfunction(init) else cls
        found[f"{where}()"] = (constructor, documented(cls.__doc__) | documented(getattr(init, "__doc__", None)))
    for name, value in vars(cls).items():
        if name.startswith("_"):
            continue
        function = value.__func__ if isinstance(value, (classmethod, staticmethod)) else value
        if inspect.isfunction(function) and own(function, None):
            # an override may rest on the documentation of the method it overrides, as inspect.getdoc does
            docs = [getattr(base.__dict__.get(name), "__doc__", None) for base in cls.__mro__ if own(base, None)]
            found[f"{where}.{name}"] = (function, set().union(*map(documented, docs)))
    return found


ALL = callables()


def test_the_check_finds_the_public_api_and_reads_google_sections():
    # the walk reaches the package's main entry points ...
    assert {"lapgrasp.simulation.simulate", "lapgrasp.model.load_robot"} <= set(ALL)
    assert len(ALL) > 100
    # ... and the parser reads entries, grouped entries and typed entries, not the prose around them
    doc = """Summary.

    Args:
        robot: The plant.
        q0, v0: Initial state.
        dt (float): Step [s].
            Not an entry: a continuation.

    Returns:
        value: not an argument.
    """
    assert documented(doc) == {"robot", "q0", "v0", "dt"}


@pytest.mark.parametrize("where", sorted(ALL))
def test_every_public_function_documents_its_arguments(where):
    function, names = ALL[where]
    missing = [p for p in parameters(function) if p not in names]
    assert not missing, f"{where} does not document {missing} in an Args: section"
