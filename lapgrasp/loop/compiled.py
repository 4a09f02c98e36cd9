"""The compiled back-end: core.py compiled with numba per variant, on the dynamics generated for two models.

:func:`compiled_loop` compiles (or loads) the generated dynamics of the two models and returns a
:class:`~lapgrasp.loop.abi.BoundLoop` whose loop, for each :class:`~lapgrasp.loop.options.Variant` a run asks
for, is a module written under the cache folder: core.py's body under a header that binds the one law's
functions as ``law_acceleration`` ..., the variant's constants (numba folds them: a branch the run cannot
take is not compiled), and the dynamics. Its name is a hash of everything that goes into it (the loop's
source, the law's functions, the constants, the dynamics' keys, numba's version): never a stale module, and
no text of a model's in the source. :func:`bind` picks the back-end.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pinocchio as pin

from .._cache import check_numba_caches, ensure_folder, load_module
from ..exceptions import ReferenceFallbackWarning, UnsupportedJoint
from . import core
from .abi import BoundLoop
from .components import (
    COMPONENT_FUNCTIONS,
    MAX_COMPONENTS,
    SENSE_FUNCTION,
    component_fingerprint,
    component_module,
    nothing,
)
from .laws import TASK_FUNCTION, law_fingerprint, law_module
from .reference import FUNCTIONS, reference_loop

if TYPE_CHECKING:
    from .._typing import FloatArray
    from .abi import Entries
    from .options import Variant


def no_kinematics(theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray) -> None:
    """The task kinematics of a loop without task frames: typed like real ones, never called.

    Args:
        theta: The model's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        K: Written: the task kinematics, zero.
    """
    K[:, :, :] = 0.0


_LOOP_VERSION = "8"
# The helpers (and the law) are inlined at numba's IR level into integrate, which is compiled
# without the runtime's reference counting (_nrt=False; run allocates its arrays and calls it once).
# With counting, each inlined call bound every array argument to a fresh variable, and each binding
# took and gave back a reference: two atomic calls per array per call, ~100 a step, 15 times the
# dynamics' cost.
_INLINE = ", inline='always', error_model='numpy'"
_OUT_OF_LINE = ", error_model='numpy'"
_JIT_OPTIONS = {"integrate": ", _nrt=False, error_model='numpy'", "run": ", error_model='numpy'",
                "regressor_by_columns": _OUT_OF_LINE,
                "run_batch": ", parallel=True, error_model='numpy'"}
#: Compiled loops of this process, by module name.
_LOADED: dict[str, Entries] = {}
#: Bound loops of this process, by their models' geometry key and folder (each keeps its variants' entries).
_BOUND: dict[tuple[str, str], BoundLoop] = {}
#: core.py's first statement, which must open a module: the generated header carries it.
_FUTURE = "from __future__ import annotations\n"


def _core_body() -> str:
    """core.py without its module docstring and its ``__future__`` import, to paste under a generated header."""
    source = inspect.getsource(core)
    tree_start = source.index('"""', 3) + 3  # after the closing quotes of the docstring
    return source[tree_start:].replace(_FUTURE, "", 1)


@functools.lru_cache(maxsize=1)
def _loop_sources() -> tuple[str, str, Any]:
    """``(body, jit lines, hash of them)``: what every compiled loop shares, read once a process.

    The hash covers the loop's source, numba's version and the jit options (the same source under other
    options is another module).
    """
    import numba

    body = _core_body()
    jit = "\n".join(f"{fn} = numba.njit(cache=_CACHE{_JIT_OPTIONS.get(fn, _INLINE)})({fn})" for fn in FUNCTIONS)
    jit += "\nc_regressor = regressor_by_columns  # the generated rnea, column by column"
    h = hashlib.sha256()
    for part in (_LOOP_VERSION, numba.__version__, body, jit):
        h.update(part.encode())
        h.update(b"\0")
    return body, jit, h


def _law_lines(variant: Variant) -> str:
    """The generated module's header for ``variant``: its constants, and its law's functions compiled."""
    module = law_module(variant.law)
    lines = [f"{name} = {value!r}" for name, value in variant.constants().items()]
    lines.append(f"import {module.__name__} as _law")
    # a regressor or task-space law's arithmetic is called out of line: inlined into every call site of
    # control, the regressor law's loops over the base parameters took 15 s of LLVM's time at a cold compile
    options = _OUT_OF_LINE if module.USES_REGRESSOR or module.USES_TASK else _INLINE
    for f in ("acceleration", "command", "rate") + ((TASK_FUNCTION,) if module.USES_TASK else ()):
        lines.append(f"law_{f} = numba.njit(cache=_CACHE{options})(_law.{f})")
    if not module.USES_TASK:
        lines.append("law_output = _no_output  # never called: the law has no task")
    for slot in range(MAX_COMPONENTS):  # the plant's components, inlined into the plant's one call site
        if slot < len(variant.components):
            module = component_module(variant.components[slot][0])
            lines.append(f"import {module.__name__} as _pc{slot}")
            lines += [f"pc{slot}_{f} = numba.njit(cache=_CACHE{_INLINE})(_pc{slot}.{f})" for f in COMPONENT_FUNCTIONS]
            lines.append(f"pc{slot}_sense = numba.njit(cache=_CACHE{_INLINE})(_pc{slot}.sense)"
                         if callable(getattr(module, SENSE_FUNCTION, None)) else f"pc{slot}_sense = _nothing")
        else:
            lines += [f"pc{slot}_{f} = _nothing  # an empty slot, never called"
                      for f in (*COMPONENT_FUNCTIONS, SENSE_FUNCTION)]
    return "\n".join(lines) + "\n"


def compiled_loop(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                  cache_dir: Path | None = None, task_frames: tuple[int, ...] = ()) -> BoundLoop:
    """The loop compiled with numba for the two models, one module per variant, from the disk cache when there.

    The dynamics are compiled (or loaded) here; a variant's loop on its first run
    (:meth:`~lapgrasp.loop.abi.BoundLoop.entries`). The inertial parameters are runtime inputs: models of
    the same geometry (a scaled or mismatched controller model) share the dynamics, the key and the loops.
    ``task_frames`` (a task-space law's) compile the task kinematics into both models' dynamics.

    Args:
        controller_model: The controller's model.
        plant_model: The plant's model.
        tool_frame: The frame of the tool force's Jacobian (0: :func:`default_tool_frame`).
        cache_dir: Where the modules are written (default :func:`lapgrasp.codegen.default_cache_dir`).
        task_frames: A task-space law's frames (ids on the controller's model).
    """
    import numba

    from ..codegen import compile_dynamics, default_cache_dir

    if "NUMBA_THREADING_LAYER" not in os.environ:
        # numba's own work queue: its idle threads block; OpenMP's spin after each parallel region, taking
        # the cores from everything else on a shared machine (and from the next chunk's own work)
        # numba.config sets its options in a function, through globals(): the type checker sees none
        numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]

    if not tool_frame:  # no tool force: bind the tip's Jacobian all the same (a loop without a tool force
        # never calls it), so that runs with and without a tool force at the tip share the dynamics
        tool_frame = default_tool_frame(plant_model)
    frames = [tool_frame]
    task = tuple(int(f) for f in task_frames)
    cdyn = compile_dynamics(controller_model, frames=frames, task=task)
    pdyn = compile_dynamics(plant_model, frames=frames, task=task)
    geometry = hashlib.sha256("\0".join((cdyn.key, pdyn.key, str(tool_frame), str(task))).encode()).hexdigest()
    key = geometry[:20]
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    if (key, str(folder)) in _BOUND:
        return _BOUND[key, str(folder)]
    none = numba.njit(cache=True)(no_kinematics)
    bindings = {"c_rnea": cdyn.rnea, "c_crba": cdyn.crba, "c_momentum": cdyn.momentum_terms, "p_aba": pdyn.aba,
                "p_jacobian": pdyn.frame(tool_frame).jacobian, "c_kinematics": cdyn.kinematics if task else none,
                "p_kinematics": pdyn.kinematics if task else none, "numba": numba, "prange": numba.prange,
                "_no_output": numba.njit(_no_output), "_nothing": numba.njit(nothing)}

    def build(variant: Variant) -> Entries:
        body, jit, static = _loop_sources()
        lines = _law_lines(variant)
        h = static.copy()
        for part in (geometry, law_fingerprint(variant.law), *(component_fingerprint(c[0]) for c in variant.components),
                     lines):
            h.update(part.encode())
            h.update(b"\0")
        name = f"lapgrasp_loop_{h.hexdigest()[:20]}"  # a hash, and no text of the model's in the source
        if name in _LOADED:
            return _LOADED[name]
        header = (f'"""Generated by lapgrasp.loop: the closed loop of one pair of models and one law '
                  f'(do not edit)."""\n{_FUTURE}'
                  "# Bound before this module runs: c_rnea, c_crba, c_momentum, c_kinematics, p_aba, p_jacobian,\n"
                  "# p_kinematics (generated dynamics), numba, prange, _no_output, _nothing, _CACHE.\n")
        source = f"{header}\n{lines}\n{body}\n\n{jit}\n"
        try:
            path: Path | None = ensure_folder(folder) / f"{name}.py"
            module = load_module(path, name, source, {**bindings, "_CACHE": True})
        except OSError:  # an unwritable cache: compile_dynamics has warned already
            path = None
            module = load_module(None, name, source, {**bindings, "_CACHE": False})
        if path is not None:  # before numba reads an index: it unpickles them
            check_numba_caches([none, *vars(module).values()])
        _LOADED[name] = entries = (module.run, module.run_batch)
        return entries

    _BOUND[key, str(folder)] = bound = BoundLoop(build, "compiled", key, folder, int(controller_model.nv))
    return bound


def _no_output(K: FloatArray, lp: FloatArray, y: FloatArray) -> None:
    """``law_output`` of a law without a task: never called (core.py calls it under ``USES_TASK``)."""


def default_tool_frame(model: pin.Model) -> int:
    """The frame a compiled loop binds the tool Jacobian of when no tool force names one.

    ``tip`` if the model has it, else its last frame (:func:`lapgrasp.simulation.default_tip_frame`'s choice).

    Args:
        model: The plant's model.
    """
    return int(model.getFrameId("tip")) if model.existFrame("tip") else model.nframes - 1


def bind(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int, backend: str,
         task_frames: tuple[int, ...] = ()) -> BoundLoop:
    """The loop on the two models, on ``backend``; each run's law and options pick its variant (:func:`run`).

    With the kinematics of ``task_frames`` (ids on the controller's model) for a task-space law.

    A model with a joint the generated dynamics do not cover runs on the
    reference back-end, with one :class:`~lapgrasp.exceptions.ReferenceFallbackWarning`
    naming the joint.

    Args:
        controller_model: The controller's model.
        plant_model: The plant's model.
        tool_frame: The frame of the tool force's Jacobian (0: :func:`default_tool_frame`).
        backend: ``"compiled"`` or ``"reference"``.
        task_frames: A task-space law's frames (ids on the controller's model).
    """
    if backend == "reference":
        return reference_loop(controller_model, plant_model, tool_frame, task_frames)
    try:
        return compiled_loop(controller_model, plant_model, tool_frame, task_frames=task_frames)
    except UnsupportedJoint as e:
        warnings.warn(ReferenceFallbackWarning(f"{e}; running on the reference back-end (Pinocchio every step, "
                                               "slower)"), stacklevel=3)
        return reference_loop(controller_model, plant_model, tool_frame, task_frames)
