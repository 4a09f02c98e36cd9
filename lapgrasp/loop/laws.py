"""The law files the loop runs, by name, as :mod:`lapgrasp.controllers` hands them over.

A law file has ``acceleration``, ``command`` and ``rate`` (and ``output`` for a task-space law) and the flags
``NZ``, ``USES_MASS``, ``USES_MOMENTUM``, ``USES_REGRESSOR``, ``USES_TASK``
(:mod:`lapgrasp.controllers.pd`); it may hold other Python too (a class, helpers): the loop runs only those
functions, and its compiled back-end's cache key covers only their sources (:func:`law_fingerprint`).
"""

from __future__ import annotations

import hashlib
import inspect
import types
from typing import TYPE_CHECKING

from ..exceptions import LoopError

if TYPE_CHECKING:
    from collections.abc import Iterable

#: The functions every law file gives, each bound in the loop as ``law_<name>``.
LAW_FUNCTIONS = ("acceleration", "command", "rate")
#: A task-space law's one more function: ``output(K, lp, y)``, the measured task (tip position, RCM error).
TASK_FUNCTION = "output"
#: The flags of a law file, each a constant of the loop compiled for it.
LAW_FLAGS = ("USES_MASS", "USES_MOMENTUM", "USES_REGRESSOR", "USES_TASK")

#: The law files the loop runs, by name: :mod:`lapgrasp.controllers` hands them over (:func:`register_laws`).
_LAW_MODULES: dict[str, types.ModuleType] = {}
#: Every law the loop runs, by file name (:func:`law_index`).
LAWS: tuple[str, ...] = ()


def register_laws(modules: Iterable[types.ModuleType]) -> None:
    """Run the law files among ``modules`` (every module with the law interface), each by its file's name.

    :mod:`lapgrasp.controllers` hands over its modules when it is imported, before any run: the controllers
    import the loop, and the loop imports no law file itself.

    Args:
        modules: Modules, the law files among them (those with ``acceleration``, ``command`` and ``rate``).

    Raises:
        LoopError: a task-space law (``USES_TASK``) without ``output(K, lp, y)``.
    """
    global LAWS
    for module in modules:
        if not all(callable(getattr(module, f, None)) for f in LAW_FUNCTIONS):
            continue
        name = module.__name__.rpartition(".")[2]
        if getattr(module, "USES_TASK", False) and not callable(getattr(module, TASK_FUNCTION, None)):
            raise LoopError(f"the task-space law {module.__name__} has no {TASK_FUNCTION}(K, lp, y), the "
                            "measured task the loop streams; define it")
        _LAW_MODULES[name] = module
    LAWS = tuple(sorted(_LAW_MODULES))


def law_index(name: str) -> int:
    """The index of the law file ``name`` (``"pd"``, ``"integral"``, ...) in :data:`LAWS`.

    Args:
        name: The law file's name under ``lapgrasp/controllers/``.
    """
    if name not in LAWS:
        raise LoopError(f"no law file {name!r} under lapgrasp/controllers/; laws: {', '.join(LAWS)}")
    return LAWS.index(name)


def law_module(name: str) -> types.ModuleType:
    """The law file ``lapgrasp.controllers.<name>``, as registered (:func:`register_laws`).

    Args:
        name: The law file's name (``"pd"``, ``"integral"``, ...).
    """
    law_index(name)
    return _LAW_MODULES[name]


def law_functions(name: str) -> dict[str, types.FunctionType]:
    """The functions of law ``name`` the loop runs, by the name the loop binds them as (``law_acceleration``, ...).

    Args:
        name: The law file's name.
    """
    module = law_module(name)
    wanted = LAW_FUNCTIONS + ((TASK_FUNCTION,) if module.USES_TASK else ())
    return {f"law_{f}": getattr(module, f) for f in wanted}


def law_fingerprint(name: str) -> str:
    """A hash of what law ``name`` puts into a compiled loop: its functions' sources, the constants they read.

    Not the law file's whole source: an edit elsewhere in it (a class, a docstring of the module) compiles
    nothing again (:func:`functions_fingerprint`).

    Args:
        name: The law file's name.
    """
    module = law_module(name)
    return functions_fingerprint(module.__name__, law_functions(name),
                                 {flag: getattr(module, flag) for flag in (*LAW_FLAGS, "NZ")})


def functions_fingerprint(label: str, functions: dict[str, types.FunctionType], flags: dict[str, object]) -> str:
    """A hash of the functions a compiled loop runs (a law's, a plant component's), bound by the names given.

    Their sources, and the module-level numbers, strings and tuples they read by name: those are frozen into
    the compiled code, so their values are part of it; and ``flags``, the file's constants the loop folds.

    Args:
        label: The file's module name.
        functions: The functions, by the name the loop binds each as.
        flags: The file's constants the loop reads, by name.
    """
    h = hashlib.sha256(label.encode())
    for bound, function in functions.items():
        h.update(f"\0{bound}\0{inspect.getsource(function)}".encode())
        read = vars(inspect.getmodule(function) or types.ModuleType(label))
        for global_name in sorted(set(function.__code__.co_names)):
            value = read.get(global_name)
            if isinstance(value, (bool, int, float, str, tuple)):
                h.update(f"\0{global_name}={value!r}".encode())
    for flag, value in flags.items():
        h.update(f"\0{flag}={value!r}".encode())
    return h.hexdigest()
