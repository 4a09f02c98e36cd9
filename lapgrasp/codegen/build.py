"""Compiling generated dynamics with numba, once per model geometry and machine.

The generated source is written to a cache folder as a module whose name is
a sha256 key of the source, numba's version and :data:`CODEGEN_VERSION`
(nothing the model calls itself reaches the file name or the source: names
are data). The source holds the geometry only (the inertial parameters are the runtime argument ``theta``), so models
that differ in masses, inertias or armature share the key and the compiled
module. The module is executed from the source generated in this process,
never from the file (:func:`lapgrasp._cache.load_module`), and its functions
are compiled with ``numba.njit(cache=True)``, so numba keeps the machine code
beside it (in ``__pycache__``) and a later process loads it instead of
compiling. The cache folder and numba's are checked first
(:mod:`lapgrasp._cache`): only this user may write them. The module file is
written only when it differs: numba's cache is keyed by the source file's
modification time.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pinocchio as pin

from .._cache import ENV as CACHE_ENV
from .._cache import LOG, check_numba_caches, ensure_folder, load_module, numba_index_exists, reporting_compile
from .._cache import folder as cache_folder
from ..exceptions import CacheWarning
from .compiled import CompiledDynamics, CompiledFrame
from .source import CODEGEN_VERSION, choose_forward_method, generate_from_tree
from .tree import read_tree

if TYPE_CHECKING:
    from .tree import Tree


def default_cache_dir() -> Path:
    """``$LAPGRASP_CACHE/codegen``, or ``~/.cache/lapgrasp/codegen`` (:func:`lapgrasp._cache.folder`)."""
    return cache_folder("codegen")


_SCALAR_FUNCTIONS = {  # name -> shapes of the arguments: 1 for a vector, 2 for a matrix; theta first
    "rnea": (1, 1, 1, 1, 1), "crba": (1, 1, 2), "gravity": (1, 1, 1), "nle": (1, 1, 1, 1),
    "aba": (1, 1, 1, 1, 1), "mass_times": (1, 1, 1, 1), "coriolis_transpose_times": (1, 1, 1, 1),
    "momentum_terms": (1, 1, 1, 1, 1, 1),
}
_FRAME_FUNCTIONS = {"frame_position": (1, 1, 1), "frame_jacobian": (1, 1, 2),
                    "frame_classical_acceleration": (1, 1, 1, 1, 1)}

#: What the closed loop binds (:mod:`lapgrasp.loop`), compiled and checked against Pinocchio when the dynamics
#: are: ``rnea``, ``crba``, ``aba``, ``momentum_terms``, the frames' Jacobians and the task kinematics. The
#: other functions compile, and are checked, on their first call (:class:`CheckedOnFirstCall`): on an 11-dof
#: arm they are a third of a cold compile that the loop never uses.
EAGER = ("rnea", "crba", "aba", "momentum_terms", "frame_jacobian", "kinematics")


def _base_name(fn: str) -> str:
    """``frame_jacobian`` of ``frame_jacobian_2``: the function's name without its frame's number."""
    head, _, tail = fn.rpartition("_")
    return head if tail.isdigit() else fn


class CheckedOnFirstCall:
    """A generated function that numba compiles on its first call, and checks against Pinocchio then.

    The check is :func:`lapgrasp.codegen.verify` of that function alone;
    afterwards, a call is one of the compiled function itself.

    Attributes:
        name: The generated function's name.
        dispatcher: Numba's dispatcher of it, compiled on its first call.

    Args:
        name, dispatcher: The attributes above.
        check: Called once, with ``name``, on the first call: it compares the function with Pinocchio
            (and calls this object again, which compiles it). ``None``: no check.
    """

    def __init__(self, name: str, dispatcher: Any, check: Callable[[str], object] | None) -> None:
        self.name = name
        self.dispatcher = dispatcher
        self._check = check

    def __call__(self, *args: Any) -> None:
        """Run the compiled function on ``args``, compiling and checking it first if this is the first call.

        Args:
            args: The generated function's arguments, float64 arrays (``theta`` first, the outputs last).
        """
        if self._check is not None:
            check, self._check = self._check, None
            check(self.name)  # calls this object again: the dispatcher compiles, the results are compared
        self.dispatcher(*args)  # a generated function returns nothing: it writes into its outputs


#: Compiled dynamics of this process, by cache key and folder: a second compile_dynamics is free, and so is
#: one of another model of the same geometry.
_LOADED: dict[tuple[str, str], CompiledDynamics] = {}
#: The same, by the geometry read from the model: a second call generates no source.
_BY_GEOMETRY: dict[tuple[str, str | None, str], CompiledDynamics] = {}


def _signature(dims: Sequence[int]) -> Any:
    """Numba's signature of a generated function: C-contiguous float64 arrays of ``dims`` dimensions, no result."""
    from numba import types

    arrays = {1: types.float64[::1], 2: types.float64[:, ::1], 3: types.float64[:, :, ::1]}
    return types.void(*(arrays[d] for d in dims))


def _cache_key(source: str) -> str:
    import numba

    h = hashlib.sha256()
    for part in (source, numba.__version__, CODEGEN_VERSION):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def _jit_options(*, cache: bool) -> dict[str, Any]:
    # error_model="numpy": 1/D of a singular M gives inf, as numpy does, instead of a Python exception check
    return {"cache": cache, "nogil": True, "error_model": "numpy"}


def _load_source(folder: Path, name: str, source: str) -> tuple[dict[str, Any], Path | None, bool]:
    """The generated module's namespace, its file and whether numba may cache beside it.

    The module is written to ``folder`` (checked: :func:`lapgrasp._cache.ensure_folder`) and executed
    from ``source`` (:func:`lapgrasp._cache.load_module`); if the folder cannot be written, it lives in
    memory, with a :class:`CacheWarning` (at :func:`compile_dynamics`' caller).

    Raises:
        UntrustedCache: another user can write the folder.
    """
    try:
        folder = ensure_folder(folder)
        path = folder / f"{name}.py"
        return vars(load_module(path, name, source)), path, True
    except OSError as e:
        warnings.warn(f"lapgrasp: cannot cache generated dynamics in {folder} ({e.strerror or e}); compiling them "
                      f"in memory, again in every process. Set {CACHE_ENV} to a writable folder.",
                      CacheWarning, stacklevel=3)  # at compile_dynamics' caller
        return vars(load_module(None, name, source)), None, False


def _wanted(tree: Tree) -> dict[str, tuple[int, ...]]:
    """The generated functions to compile, each with the dimensions of its arguments (:func:`_signature`)."""
    wanted = dict(_SCALAR_FUNCTIONS)
    for k in range(len(tree.frames)):
        wanted.update({f"{base}_{k}": dims for base, dims in _FRAME_FUNCTIONS.items()})
    if tree.task:
        wanted["kinematics"] = (1, 1, 1, 3)
    return wanted


def _dispatchers(namespace: dict[str, Any], wanted: dict[str, tuple[int, ...]], path: Path | None, *,
                 cache: bool) -> tuple[dict[str, Any], bool]:
    """Numba's dispatchers of the ``wanted`` functions of ``namespace``, and whether they cache.

    If numba finds no writable cache location beside ``path``, they compile in memory, with a
    :class:`CacheWarning` (at :func:`compile_dynamics`' caller).
    """
    import numba

    dispatchers = {}
    try:
        for fn in wanted:
            dispatchers[fn] = numba.njit(**_jit_options(cache=cache))(namespace[fn])
    except RuntimeError as e:  # numba found no writable cache location
        if not cache:
            raise
        warnings.warn(f"lapgrasp: numba cannot cache beside {path} ({e}); compiling in memory",
                      CacheWarning, stacklevel=3)  # at compile_dynamics' caller
        cache = False
        dispatchers = {fn: numba.njit(**_jit_options(cache=False))(namespace[fn]) for fn in wanted}
    return dispatchers, cache


def _compile_eager(eager: dict[str, Any], wanted: dict[str, tuple[int, ...]], label: str, folder: Path, nv: int, *,
                   cache: bool) -> int:
    """Compile (or load from numba's cache) the ``eager`` dispatchers, saying so to the log; the cache misses."""
    warm = cache and all(numba_index_exists(d) for d in eager.values())
    with contextlib.ExitStack() as stack:
        if not warm:  # a rule of thumb until this machine has timed one: seconds grow with the CRBA's nv^2 terms
            stack.enter_context(reporting_compile(f"dynamics of {label}", folder if cache else None, 2 + nv**2 / 4))
        for fn in eager:
            eager[fn].compile(_signature(wanted[fn]))
    misses: int = sum(sum(d.stats.cache_misses.values()) for d in eager.values()) if cache else len(eager)
    if warm and misses:
        LOG.info("lapgrasp: compiled dynamics of %s: numba's cache in %s did not fit this machine", label, folder)
    return misses


def compile_dynamics(model: pin.Model, frames: Sequence[str | int] = (), cache_dir: str | Path | None = None,
                     forward: str | None = None, *, verify: bool = True, samples: int = 20,
                     seed: int = 0, task: Sequence[str | int] = ()) -> CompiledDynamics:
    """Generate ``model``'s dynamics, compile them with numba (or load them from its cache), check them.

    A cold compile takes seconds to a minute (numba and LLVM on a few
    thousand lines) and says so on stderr; later processes load the machine
    code from ``cache_dir`` in well under a second. The result depends on
    ``model``'s geometry only: call it with ``theta =
    inertial_parameters(model)``, or the parameters of any model of the same
    geometry. A second model of the same geometry in this process gets the
    same object back (unverified: it is the same code).

    Args:
        model: The (reduced) Pinocchio model.
        frames: Frame names or ids whose position, Jacobian and acceleration to compile.
        cache_dir: Where the generated module and numba's cache live
            (default :func:`default_cache_dir`). If it cannot be written, the
            functions are compiled in memory, with a :class:`CacheWarning`.
        forward: ``"aba"`` or ``"ldlt"`` for ``aba``; default: the one with fewer operations.
        verify: Compare every function with Pinocchio (:func:`lapgrasp.codegen.verify`), with ``model``'s
            own parameters.
        samples: The number of random states of that comparison.
        seed: The seed of their random generator.
        task: Frame names or ids of the task kinematics (``kinematics``): one function for them all.

    Raises:
        UnsupportedJoint: a joint the generator does not cover.
        CodegenMismatch: the compiled functions differ from Pinocchio's.
    """
    tree = read_tree(model, frames, task)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    # the tree (a frozen dataclass of the geometry) names the code: generating it is what costs, not reading it
    geometry = (repr(tree), forward, str(folder))
    if geometry in _BY_GEOMETRY:
        return _BY_GEOMETRY[geometry]
    forward = forward or choose_forward_method(tree)
    source, ops = generate_from_tree(tree, forward)
    key = _cache_key(source)
    memo = (key, str(folder))
    if memo in _LOADED:
        _BY_GEOMETRY[geometry] = _LOADED[memo]
        return _LOADED[memo]
    name = f"lapgrasp_dynamics_{key[:24]}"  # a hash: names from the model never reach a file name
    label = f"{tree.name!r} ({tree.nv} dof)"
    t0 = time.perf_counter()
    namespace, path, cache = _load_source(folder, name, source)
    wanted = _wanted(tree)
    dispatchers, cache = _dispatchers(namespace, wanted, path, cache=cache)
    if cache:  # before numba reads an index: it unpickles them
        check_numba_caches(dispatchers.values())
    eager = {fn: d for fn, d in dispatchers.items() if _base_name(fn) in EAGER}
    misses = _compile_eager(eager, wanted, label, folder, tree.nv, cache=cache)
    seconds = time.perf_counter() - t0
    result: CompiledDynamics | None = None

    def check(fn: str) -> None:
        if verify:
            from .oracle import verify as check_against_pinocchio

            assert result is not None  # bound below, before any function can be called
            check_against_pinocchio(model, result, samples=samples, seed=seed, only={_base_name(fn)})
    functions = {fn: (d if fn in eager else CheckedOnFirstCall(fn, d, check)) for fn, d in dispatchers.items()}
    compiled_frames = tuple(
        CompiledFrame(f.name, f.id, functions[f"frame_position_{k}"], functions[f"frame_jacobian_{k}"],
                      functions[f"frame_classical_acceleration_{k}"])
        for k, f in enumerate(tree.frames)
    )
    result = CompiledDynamics(
        name=tree.name, nq=tree.nq, nv=tree.nv, n_parameters=tree.n_parameters, frames=compiled_frames,
        forward=forward, source=source, path=path, key=key, operations=ops,
        kinematics=dispatchers.get("kinematics"), task_frame_ids=tuple(f.id for f in tree.task),
        loaded_from_cache=cache and misses == 0, seconds=seconds,
        **{fn: functions[fn] for fn in _SCALAR_FUNCTIONS},
    )
    if verify:
        from .oracle import verify as check_against_pinocchio

        check_against_pinocchio(model, result, samples=samples, seed=seed, only=EAGER)
    if cache:
        _LOADED[memo] = result
        _BY_GEOMETRY[geometry] = result
    return result
