"""The closed loop's back-ends: one loop (:mod:`lapgrasp.loop.core`), bound to a law and two models.

``bind(controller_model, plant_model, tool_frame, backend)`` returns a
:class:`BoundLoop` whose ``run`` is :func:`lapgrasp.loop.core.run_batch` with
the names it calls bound, every law of :data:`LAWS` among them (the law is a
runtime argument, like every option):

- ``"reference"``: Pinocchio's ``rnea``, ``crba``, ``aba`` (a Cholesky solve on
  mimic models), ``computeCoriolisMatrix``, ``computeGeneralizedGravity`` and
  ``computeFrameJacobian``, every step, and the law's functions as Python.
  Slow and complete: the executable definition.
- ``"compiled"``: the straight-line dynamics generated from the same models
  (:mod:`lapgrasp.codegen`), and the loop and the law compiled with numba into
  a module cached on disk under a key that hashes the loop's, the law's and
  the dynamics' sources (:func:`compiled_loop`).

:class:`LoopOptions` declares the loop's options once and validates them
once; both back-ends take them as runtime values.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import math
import os
import types
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pinocchio as pin

from .._cache import check_numba_caches, ensure_folder, load_module, numba_index_exists, reporting_compile
from .._io import show
from ..exceptions import LapgraspError, LoopError, ReferenceFallbackWarning, UnsupportedJoint
from . import core

if TYPE_CHECKING:
    from collections.abc import Callable, Collection, Iterable

    from .._typing import FloatArray, IntArray

    # _metrics_of_samples runs with core's globals (_compiled_metrics): these names are core's
    from .core import (
        MET_DIVERGED,
        MET_LAST_OUT,
        MET_NONFINITE,
        MET_RCM_MAX,
        MET_SIZE,
        metrics_sample,
        task_metrics_sample,
    )

    #: A model's (model, data) for the parameters ``theta`` (:func:`reference_dynamics`).
    _ModelOf = Callable[[FloatArray], tuple[pin.Model, pin.Data]]

BACKENDS = ("compiled", "reference")
INTEGRATORS = {"euler": core.EULER, "rk4": core.RK4}
ANTI_WINDUP = {None: core.AW_NONE, "conditional": core.AW_CONDITIONAL, "back-calculation": core.AW_BACK_CALCULATION}


@dataclass(frozen=True)
class LoopOptions:
    """Every option of the closed loop, declared once.

    Attributes:
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        ratio: 0 for continuous-time control, else the controller's period in plant steps.
        saturate: Clip the command at the effort limits.
        anti_windup: ``None``, ``"conditional"`` or ``"back-calculation"`` (needs ``saturate`` and a state).
        feedforward: Subtract the measured disturbance from the command.
        tool_force: The disturbance is a world force [N] at the tool frame, felt through ``J(q)^T``.
        lossy: The plant has joint damping or friction.
        backend: ``"compiled"`` or ``"reference"``.
    """

    integrator: str = "rk4"
    ratio: int = 0
    saturate: bool = False
    anti_windup: str | None = None
    feedforward: bool = False
    tool_force: bool = False
    lossy: bool = False
    backend: str = "compiled"

    def validate(self, law: str | None = None) -> LoopOptions:
        """Raise :class:`~lapgrasp.exceptions.LoopError` naming the first option that does not fit; return ``self``.

        Args:
            law: The law file the options run with (``"pd"``, ``"integral"``, ...): anti-windup needs one
                whose state integrates the error (one that gives ``torque_per_state``). ``None`` checks the
                options alone, and refuses anti-windup.
        """
        _choice("integrator", self.integrator, INTEGRATORS)
        if isinstance(self.ratio, bool) or not isinstance(self.ratio, int) or self.ratio < 0:
            raise LoopError(f"the control ratio must be a whole number of plant steps >= 0, got {show(self.ratio)}")
        if self.anti_windup is not None:
            _choice("anti_windup", self.anti_windup, [m for m in ANTI_WINDUP if m], "(or None)")
            integral = [name for name in LAWS if hasattr(law_module(name), "torque_per_state")]
            if not self.saturate or law not in integral:
                raise LoopError(f"anti_windup needs saturate=True and an integral law ({', '.join(integral)}); "
                                f"got saturate={self.saturate} and law {law!r}")
        _choice("backend", self.backend, BACKENDS)
        for name in ("saturate", "feedforward", "tool_force", "lossy"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise LoopError(f"{name} must be True or False, got {show(getattr(self, name))}")
        return self


def _choice(option: str, value: Any, choices: Collection[str], tail: str = "") -> None:
    """Refuse ``value`` unless it is one of the names ``choices``, in the one message every path gives."""
    if not isinstance(value, str) or value not in choices:
        raise LoopError(f"{option} {show(value)} is unknown; choose one of {', '.join(choices)}"
                        + (f" {tail}" if tail else ""))


def no_kinematics(theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray) -> None:
    """The task kinematics of a loop without task frames: typed like real ones, never called.

    Args:
        theta: The model's inertial parameters.
        q: Position [rad].
        v: Velocity [rad/s].
        K: Written: the task kinematics, zero.
    """
    K[:, :, :] = 0.0


_LAW_FUNCTIONS = ("acceleration", "command", "rate")
#: A task-space law's one more function: ``output(K, lp, y)``, the measured task (tip position, RCM error).
_TASK_FUNCTION = "output"


#: The law files the loop runs, by name: :mod:`lapgrasp.controllers` hands them over (:func:`register_laws`).
_LAW_MODULES: dict[str, types.ModuleType] = {}
#: Every law the loop runs, by file name; a law's index here is the loop's runtime ``law`` argument.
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
        if not all(callable(getattr(module, f, None)) for f in _LAW_FUNCTIONS):
            continue
        name = module.__name__.rpartition(".")[2]
        if getattr(module, "USES_TASK", False) and not callable(getattr(module, _TASK_FUNCTION, None)):
            raise LoopError(f"the task-space law {module.__name__} has no {_TASK_FUNCTION}(K, lp, y), the "
                            "measured task the loop streams; define it")
        _LAW_MODULES[name] = module
    LAWS = tuple(sorted(_LAW_MODULES))
    _law_glue.cache_clear()  # the compiled loop's dispatch covers every law
    _loop_sources.cache_clear()


def law_index(name: str) -> int:
    """The loop's index of the law file ``name`` (``"pd"``, ``"integral"``, ...).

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


def _law_bindings() -> dict[str, Any]:
    """The reference back-end's law names: dispatch on the law's index in Python."""
    modules = [law_module(name) for name in LAWS]
    return {
        "law_acceleration": lambda law, *args: modules[law].acceleration(*args),
        "law_command": lambda law, *args: modules[law].command(*args),
        "law_rate": lambda law, *args: modules[law].rate(*args),
        "law_uses_mass": lambda law: bool(modules[law].USES_MASS),
        "law_uses_momentum": lambda law: bool(modules[law].USES_MOMENTUM),
        "law_uses_regressor": lambda law: bool(modules[law].USES_REGRESSOR),
        "law_uses_task": lambda law: bool(modules[law].USES_TASK),
        "law_task_output": lambda law, *args: modules[law].output(*args),
    }


@functools.lru_cache(maxsize=1)
def _law_glue() -> str:
    """Source of the compiled back-end's law dispatch: numba-compiled if-chains over :data:`LAWS`."""
    lines = []
    for i, name in enumerate(LAWS):
        module = law_module(name)
        lines.append(f"import {module.__name__} as _law{i}")
        # a regressor or task-space law's arithmetic is called out of line: inlined into every call site of
        # control, the regressor law's loops over the base parameters took 15 s of LLVM's time at every cold
        # compile, for one law
        options = _OUT_OF_LINE if module.USES_REGRESSOR or module.USES_TASK else _INLINE
        for f in _LAW_FUNCTIONS + ((_TASK_FUNCTION,) if module.USES_TASK else ()):
            lines.append(f"_law{i}_{f} = numba.njit(cache=_CACHE{options})(_law{i}.{f})")
    for f in _LAW_FUNCTIONS:
        params = list(inspect.signature(getattr(law_module(LAWS[0]), f)).parameters)
        lines.append(f"\n\n@numba.njit(cache=_CACHE{_INLINE})\ndef law_{f}(law, {', '.join(params)}):")
        for i in range(len(LAWS)):
            lines.append(f"    {'if' if i == 0 else 'elif'} law == {i}:\n        _law{i}_{f}({', '.join(params)})")
    task_laws = [i for i, name in enumerate(LAWS) if law_module(name).USES_TASK]
    lines.append(f"\n\n@numba.njit(cache=_CACHE{_INLINE})\ndef law_task_output(law, K, lp, y):")
    for k, i in enumerate(task_laws):
        lines.append(f"    {'if' if k == 0 else 'elif'} law == {i}:\n        _law{i}_{_TASK_FUNCTION}(K, lp, y)")
    if not task_laws:
        lines.append("    pass")
    for flag in ("mass", "momentum", "regressor", "task"):
        lines.append(f"\n\n@numba.njit(cache=_CACHE{_INLINE})\ndef law_uses_{flag}(law):")
        flags = [bool(getattr(law_module(name), f"USES_{flag.upper()}")) for name in LAWS]
        lines.append(f"    return {' or '.join(f'law == {i}' for i, v in enumerate(flags) if v) or 'False'}")
    return "\n".join(lines) + "\n"


def symmetric_from_upper(upper: FloatArray) -> FloatArray:
    """M from CRBA's upper triangle, the one every Pinocchio version fills.

    Args:
        upper: ``(n, n)``, of which the upper triangle is read.
    """
    M: FloatArray = np.triu(upper) + np.triu(upper, 1).T
    return M


def reference_dynamics(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                       task_frames: tuple[int, ...] = ()) -> dict[str, Callable[..., None]]:
    """The loop's dynamics names bound to Pinocchio's own algorithms (a fresh Data each).

    ``theta`` is honoured as the compiled back-end honours it: an empty one, or the model's own, runs on
    the model; any other (a payload, a study's model error) on a copy that carries it
    (:func:`lapgrasp.parameters.model_with_parameters`), made once per distinct ``theta``.

    Args:
        controller_model: The controller's model (``c_*``).
        plant_model: The plant's model (``p_*``).
        tool_frame: The frame of ``p_jacobian``.
        task_frames: The frames of ``c_kinematics`` and ``p_kinematics``.
    """
    from ..codegen import inertial_parameters
    from ..model import forward_dynamics_function
    from ..parameters import model_with_parameters, modified_regressor

    def with_theta(model: pin.Model) -> _ModelOf:
        own = inertial_parameters(model).tobytes()
        models: dict[bytes, tuple[pin.Model, pin.Data]] = {}

        def of(theta: FloatArray) -> tuple[pin.Model, pin.Data]:
            key = theta.tobytes()
            if not theta.size or key == own:
                key = own
            if key not in models:
                m = model if key == own else model_with_parameters(model, theta)
                models[key] = (m, m.createData())
            return models[key]
        return of

    c_of, p_of = with_theta(controller_model), with_theta(plant_model)
    forward = forward_dynamics_function(plant_model)
    rdata = controller_model.createData()

    def c_rnea(theta: FloatArray, q: FloatArray, v: FloatArray, a: FloatArray, tau: FloatArray) -> None:
        m, d = c_of(theta)
        tau[:] = pin.rnea(m, d, q, v, a)

    def c_crba(theta: FloatArray, q: FloatArray, M: FloatArray) -> None:
        m, d = c_of(theta)
        M[:, :] = symmetric_from_upper(pin.crba(m, d, q))

    def c_momentum(theta: FloatArray, q: FloatArray, v: FloatArray, p: FloatArray, ctv: FloatArray,
                   g: FloatArray) -> None:
        m, d = c_of(theta)
        p[:] = symmetric_from_upper(pin.crba(m, d, q)) @ v
        ctv[:] = pin.computeCoriolisMatrix(m, d, q, v).T @ v
        g[:] = pin.computeGeneralizedGravity(m, d, q)

    def c_regressor(basis: IntArray, unit: FloatArray, q: FloatArray, v: FloatArray, vr: FloatArray,
                    ar: FloatArray, inv_eps: float, work: FloatArray, Y: FloatArray) -> None:
        # eps: the model's, as inv_eps is
        Y[:, :] = modified_regressor(controller_model, rdata, q, v, vr, ar)[:, basis]

    def p_aba(theta: FloatArray, q: FloatArray, v: FloatArray, tau: FloatArray, a: FloatArray) -> None:
        m, d = p_of(theta)
        a[:] = forward(m, d, q, v, tau)

    def p_jacobian(theta: FloatArray, q: FloatArray, J: FloatArray) -> None:
        m, d = p_of(theta)
        J[:, :] = pin.computeFrameJacobian(m, d, q, tool_frame, pin.LOCAL_WORLD_ALIGNED)[:3]

    def kinematics_of(of: _ModelOf) -> Callable[[FloatArray, FloatArray, FloatArray, FloatArray], None]:
        def kinematics(theta: FloatArray, q: FloatArray, v: FloatArray, K: FloatArray) -> None:
            # codegen.source.kinematics_layout
            m, d = of(theta)
            _frame_kinematics(m, d, q, v, task_frames, K)
        return kinematics

    return {"c_rnea": c_rnea, "c_crba": c_crba, "c_momentum": c_momentum, "c_regressor": c_regressor,
            "p_aba": p_aba, "p_jacobian": p_jacobian, "c_kinematics": kinematics_of(c_of),
            "p_kinematics": kinematics_of(p_of)}


def _frame_kinematics(m: pin.Model, d: pin.Data, q: FloatArray, v: FloatArray, task_frames: tuple[int, ...],
                      K: FloatArray) -> None:
    """The task kinematics of ``task_frames`` at ``(q, v)`` into ``K`` (codegen.source.kinematics_layout)."""
    nv = m.nv
    pin.forwardKinematics(m, d, q, v, np.zeros(nv))
    pin.updateFramePlacements(m, d)
    pin.computeJointJacobians(m, d, q)
    for k, fid in enumerate(task_frames):
        K[k, :, :nv] = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        K[k, :3, nv] = acc.linear
        K[k, 3:, nv] = acc.angular
        K[k, :3, nv + 1] = d.oMf[fid].translation
        K[k, :3, nv + 2:nv + 5] = d.oMf[fid].rotation


@dataclass(frozen=True)
class BoundLoop:
    """The loop with its names bound.

    ``run_batch`` is :func:`lapgrasp.loop.core.run_batch`, ``run_one`` :func:`lapgrasp.loop.core.run` (what
    ``run_batch`` runs per point, without a parallel region, so a single simulation does not compile one).

    Attributes:
        run_batch: :func:`lapgrasp.loop.core.run_batch`, bound.
        run_one: :func:`lapgrasp.loop.core.run`, bound.
        backend: ``"compiled"`` or ``"reference"``.
        key: The compiled module's key (the hash of its sources); empty on the reference back-end.
        folder: The cache folder it is compiled into (``None``: in memory, or the reference back-end).
        nv: The models' number of joints, for the compile's message.
    """

    run_batch: Callable[..., None]
    run_one: Callable[..., int]
    backend: str
    key: str = ""
    folder: Path | None = None
    nv: int = 0

    def reporting(self, *, batch: bool) -> contextlib.AbstractContextManager[None]:
        """Around a call of ``run_batch`` (``batch``) or ``run_one``: a cold compile says so, with its time.

        Args:
            batch: The call is of ``run_batch``.
        """
        dispatcher = self.run_batch if batch else self.run_one
        if self.backend != "compiled" or getattr(dispatcher, "overloads", True) or \
                (self.folder is not None and numba_index_exists(dispatcher)):
            return contextlib.nullcontext()  # compiled or loaded already, or loaded from the cache now
        what = f"the closed loop{' of a batch' if batch else ''} for {self.nv}-dof models"
        return reporting_compile(what, self.folder, 15 + 2 * self.nv)  # a rule of thumb: 19 s at 2 dof, 27 at 6


def _reference_namespace(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                         task_frames: tuple[int, ...] = ()) -> dict[str, Any]:
    """core.py's functions with Pinocchio and the laws' Python bound: the same code objects, new globals."""
    namespace: dict[str, Any] = dict(vars(core))
    namespace.update(_law_bindings())
    namespace.update(reference_dynamics(controller_model, plant_model, tool_frame, task_frames))
    namespace["prange"] = range
    for name in _FUNCTIONS:
        namespace[name] = types.FunctionType(getattr(core, name).__code__, namespace, name)
    return namespace


def _reference_loop(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                    task_frames: tuple[int, ...] = ()) -> BoundLoop:
    namespace = _reference_namespace(controller_model, plant_model, tool_frame, task_frames)
    return BoundLoop(namespace["run_batch"], namespace["run"], "reference")


def reference_control(controller_model: pin.Model, task_frames: tuple[int, ...] = ()) -> Callable[..., None]:
    """:func:`lapgrasp.loop.core.control` on Pinocchio for ``controller_model``: one evaluation of a law.

    As :meth:`lapgrasp.controllers.Controller.evaluate` gives it.

    Args:
        controller_model: The controller's model.
        task_frames: A task-space law's frames (ids on ``controller_model``).
    """
    control: Callable[..., None] = _reference_namespace(controller_model, controller_model, 0, task_frames)["control"]
    return control


_LOOP_VERSION = "6"
# The helpers (and the law glue) are inlined at numba's IR level into integrate, which is compiled
# without the runtime's reference counting (_nrt=False; run allocates its arrays and calls it once).
# With counting, each inlined call bound every array argument to a fresh variable, and each binding
# took and gave back a reference: two atomic calls per array per call, ~100 a step, 15 times the
# dynamics' cost. Out of line, a call passes each array as 7 words: ~30 arrays, a few hundred a call.
_INLINE = ", inline='always', error_model='numpy'"
_OUT_OF_LINE = ", error_model='numpy'"
_JIT_OPTIONS = {"integrate": ", _nrt=False, error_model='numpy'", "run": ", error_model='numpy'",
                "regressor_by_columns": _OUT_OF_LINE,
                "run_batch": ", parallel=True, error_model='numpy'"}
#: The functions of core.py, compiled in this order (callees first).
_FUNCTIONS = ("regressor_by_columns", "control", "plant", "metrics_sample", "task_metrics_sample", "task_sample",
              "reference_at", "integrate", "run",
              "run_batch")
_LOADED: dict[str, BoundLoop] = {}


#: core.py's first statement, which must open a module: the generated header carries it.
_FUTURE = "from __future__ import annotations\n"


def _core_body() -> str:
    """core.py without its module docstring and its ``__future__`` import, to paste under a generated header."""
    source = inspect.getsource(core)
    tree_start = source.index('"""', 3) + 3  # after the closing quotes of the docstring
    return source[tree_start:].replace(_FUTURE, "", 1)


@functools.lru_cache(maxsize=1)
def _loop_sources() -> tuple[str, str, str, Any]:
    """``(body, law glue, jit lines, hash of them all)``: what every compiled loop shares, read once a process.

    The hash covers the loop's and every law's source, numba's version and the jit options (the same
    source under other options is another module).
    """
    import numba

    body = _core_body()
    glue = _law_glue()
    jit = "\n".join(f"{fn} = numba.njit(cache=_CACHE{_JIT_OPTIONS.get(fn, _INLINE)})({fn})" for fn in _FUNCTIONS)
    jit += "\nc_regressor = regressor_by_columns  # the generated rnea, column by column"
    h = hashlib.sha256()
    for part in (_LOOP_VERSION, numba.__version__, body, glue, jit,
                 *(inspect.getsource(law_module(name)) for name in LAWS)):
        h.update(part.encode())
        h.update(b"\0")
    return body, glue, jit, h


def compiled_loop(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                  cache_dir: Path | None = None, task_frames: tuple[int, ...] = ()) -> BoundLoop:
    """The loop compiled with numba for the two models, every law in it, from the disk cache when it is there.

    The module written is ``core.py`` under a header that binds the generated
    dynamics and dispatches on the law; its name hashes every source that goes
    into it, so an edit to the loop, a law or a model compiles a new one, never
    a stale one. The law and every option are runtime arguments: one compile per
    pair of models serves them all. ``task_frames`` (a task-space law's) compile the task kinematics
    into both models' dynamics: the same geometry then stays one module.

    Args:
        controller_model: The controller's model.
        plant_model: The plant's model.
        tool_frame: The frame of the tool force's Jacobian (0: :func:`default_tool_frame`).
        cache_dir: Where the module is written (default :func:`lapgrasp.codegen.default_cache_dir`).
        task_frames: A task-space law's frames (ids on the controller's model).
    """
    import numba

    from ..codegen import compile_dynamics, default_cache_dir

    if "NUMBA_THREADING_LAYER" not in os.environ:
        # numba's own work queue: its idle threads block; OpenMP's spin after each parallel region, taking
        # the cores from everything else on a shared machine (and from the next chunk's own work)
        # numba.config sets its options in a function, through globals(): the type checker sees none
        numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]

    if not tool_frame:  # no tool force: bind the tip's Jacobian all the same (it is never called, the flag being
        # a runtime value), so that runs with and without a tool force at the tip share one compiled loop
        tool_frame = default_tool_frame(plant_model)
    frames = [tool_frame]
    # inertial parameters are runtime inputs: models of the same geometry (a scaled or mismatched
    # controller model) share one compiled module, and so one loop
    task = tuple(int(f) for f in task_frames)
    cdyn = compile_dynamics(controller_model, frames=frames, task=task)
    pdyn = compile_dynamics(plant_model, frames=frames, task=task)
    body, glue, jit, static = _loop_sources()
    h = static.copy()
    for part in (cdyn.key, pdyn.key, str(tool_frame), str(task)):
        h.update(part.encode())
        h.update(b"\0")
    key = h.hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key]
    name = f"lapgrasp_loop_{key}"  # a hash, and no text of the model's in the source: its names are data
    header = (f'"""Generated by lapgrasp.loop: the closed loop of one pair of models (do not edit)."""\n{_FUTURE}'
              "# Bound before this module runs: c_rnea, c_crba, c_momentum, c_kinematics, p_aba, p_jacobian,\n"
              "# p_kinematics (generated dynamics), numba, prange, _CACHE.\n")
    source = f"{header}\n{glue}\n{body}\n\n{jit}\n"
    frame = pdyn.frame(tool_frame).jacobian
    none = numba.njit(cache=True)(no_kinematics)
    bindings = {"c_rnea": cdyn.rnea, "c_crba": cdyn.crba, "c_momentum": cdyn.momentum_terms, "p_aba": pdyn.aba,
                "p_jacobian": frame, "c_kinematics": cdyn.kinematics if task else none,
                "p_kinematics": pdyn.kinematics if task else none, "numba": numba, "prange": numba.prange}
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    try:
        path: Path | None = ensure_folder(folder) / f"{name}.py"
        module = load_module(path, name, source, {**bindings, "_CACHE": True})
    except OSError:  # an unwritable cache: compile_dynamics has warned already
        path = None
        module = load_module(None, name, source, {**bindings, "_CACHE": False})
    if path is not None:  # before numba reads an index: it unpickles them
        check_numba_caches([none, *vars(module).values()])
    bound = BoundLoop(module.run_batch, module.run, "compiled", key, path.parent if path is not None else None,
                      int(controller_model.nv))
    _LOADED[key] = bound
    return bound


def default_tool_frame(model: pin.Model) -> int:
    """The frame a compiled loop binds the tool Jacobian of when no tool force names one.

    ``tip`` if the model has it, else its last frame (:func:`lapgrasp.simulation.default_tip_frame`'s choice).

    Args:
        model: The plant's model.
    """
    return int(model.getFrameId("tip")) if model.existFrame("tip") else model.nframes - 1


def bind(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int, backend: str,
         task_frames: tuple[int, ...] = ()) -> BoundLoop:
    """The loop on the two models, on ``backend`` (every law: :func:`run` takes the law's index).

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
        return _reference_loop(controller_model, plant_model, tool_frame, task_frames)
    try:
        return compiled_loop(controller_model, plant_model, tool_frame, task_frames=task_frames)
    except UnsupportedJoint as e:
        warnings.warn(ReferenceFallbackWarning(f"{e}; running on the reference back-end (Pinocchio every step, "
                                               "slower)"), stacklevel=3)
        return _reference_loop(controller_model, plant_model, tool_frame, task_frames)


@dataclass
class Points:
    """What varies from point to point of a batch, one row per point (N rows).

    Attributes:
        x0: Initial ``q``, ``v`` and the law's state ``z``, ``(N, 2 n + nz)``.
        kp, kd, ki, ko, kb, lim: Gains, observer gain, back-calculation gain and effort limits, ``(N, n)``.
        dscale: Disturbance scale, ``(N,)``.
        c_theta: The controller's inertial parameters per point (model error), ``(N, parameters)``
            (:func:`lapgrasp.codegen.inertial_parameters`; any width on the reference back-end).
        amp, omega: Amplitude and frequency of a sinusoid reference evaluated in the loop, ``(N, n)``
            (used only with ``Shared.sinusoid``).
        lp: A regressor law's own parameters, ``(N, m)`` (the adaptive law's Gamma and bounds); default none.
        p_payload: The plant's parameters once it holds a payload (``Shared.k_payload``),
            ``(N, parameters)``; default the plant's own.
    """

    x0: FloatArray
    kp: FloatArray
    kd: FloatArray
    ki: FloatArray
    ko: FloatArray
    kb: FloatArray
    lim: FloatArray
    dscale: FloatArray
    c_theta: FloatArray
    amp: FloatArray
    omega: FloatArray
    lp: FloatArray | None = None
    p_payload: FloatArray | None = None

    @property
    def N(self) -> int:  # noqa: N802 - the batch size's usual name
        """The number of points."""
        return int(self.kp.shape[0])


@dataclass
class Shared:
    """What every point of a batch shares.

    The plant's parameters, reference, disturbance, plant losses, metrics band; a regressor law's base
    columns (``basis``); the sample at which the plant grasps its payload (``k_payload``, default never); a
    task-space law's reference ``(x_d, v_d, a_d)`` per sample and at the midpoints (``tref``, ``tref_mid``,
    ``(steps + 1, 9)`` and ``(steps, 9)``).

    Attributes:
        p_theta: The plant's inertial parameters (:func:`lapgrasp.codegen.inertial_parameters`).
        nz: Size of the law's internal state.
        steps: Number of plant steps.
        dt: The length of a step [s].
        ref: The joint reference ``(q_d, v_d, a_d)`` per sample, ``(steps + 1, 3 n)``.
        ref_mid: The joint reference at the midpoints, ``(steps, 3 n)`` (RK4).
        dist: The disturbance per sample: a joint torque (n) [N m] or, with a tool force, a world force (3) [N].
        dist_mid: The disturbance at the midpoints (RK4).
        meas: The measured disturbance per sample (feed-forward), ``(steps + 1, n)`` [N m].
        damping: The plant's viscous damping per joint [N m s/rad].
        friction: The plant's Coulomb friction per joint [N m].
        inv_eps: ``1 / eps`` of the friction's ``tanh(v / eps)`` [s/rad].
        band: The rejection band of the metrics [rad].
        k_settle: The first sample that counts as settled.
        sinusoid: Evaluate the reference ``offset + amp sin(omega t + phase)`` in the loop instead of ``ref``.
        phase: The sinusoid's phase per joint [rad]; default zero.
        offset: The sinusoid's offset per joint [rad]; default zero.
        basis: A regressor law's base columns among the controller's parameters; default none.
        k_payload: The sample at which the plant grasps its payload; default never.
        tref: A task-space law's reference ``(x_d, v_d, a_d)`` per sample, ``(steps + 1, 9)``.
        tref_mid: The task reference at the midpoints, ``(steps, 9)``.
    """

    p_theta: FloatArray
    nz: int
    steps: int
    dt: float
    ref: FloatArray
    ref_mid: FloatArray
    dist: FloatArray
    dist_mid: FloatArray
    meas: FloatArray
    damping: FloatArray
    friction: FloatArray
    inv_eps: float
    band: float
    k_settle: int
    sinusoid: bool = False
    phase: FloatArray | None = None
    offset: FloatArray | None = None
    basis: IntArray | None = None
    k_payload: int | None = None
    tref: FloatArray | None = None
    tref_mid: FloatArray | None = None


def run(bound: BoundLoop, law: str, options: LoopOptions, shared: Shared, points: Points, *,
        record: bool = False) -> tuple[FloatArray | None, FloatArray, IntArray]:
    """Run N closed loops (N = 1 for a single simulation) in one call of :func:`lapgrasp.loop.core.run_batch`.

    Args:
        bound: The loop on the two models (:func:`bind`).
        law: The law file (``"pd"``, ``"integral"``, ...).
        options: The loop's options, validated.
        shared: What every point shares.
        points: What varies from point to point.
        record: Record every sample of every point.

    Returns:
        ``(records, metrics, counts)``: records ``(N, steps + 1, 9 n + nz)`` (a task-space law: ``+ 4``, the
        tip and the RCM error) if ``record`` else ``None``; the streamed metrics ``(N, MET_SIZE)``; the
        samples each point ran (fewer than ``steps + 1`` if it diverged).
    """
    n = points.kp.shape[1]
    N = points.N
    module = law_module(law)
    # q, v, a, u, z, d, q_d, v_d, a_d, u_ff, and a task-space law's tip and RCM error
    width = 9 * n + shared.nz + (core.TASK_RECORD if module.USES_TASK else 0)
    rec = np.full((N, shared.steps + 1 if record else 1, width), math.nan)
    met = np.zeros((N, core.MET_SIZE))
    counts = np.zeros(N, dtype=np.int64)
    f = np.ascontiguousarray
    phase = shared.phase if shared.phase is not None else np.zeros(n)
    offset = shared.offset if shared.offset is not None else np.zeros(n)
    basis = shared.basis if shared.basis is not None else np.zeros(0, dtype=np.int64)
    lp = points.lp if points.lp is not None else np.zeros((N, 0))
    p_payload = points.p_payload if points.p_payload is not None else np.tile(shared.p_theta, (N, 1))
    k_payload = shared.steps + 1 if shared.k_payload is None else int(shared.k_payload)
    n_frames, task_rows = (len(module.FRAMES), module.ROWS) if module.USES_TASK else (0, 0)
    tref = shared.tref if shared.tref is not None else np.zeros((1, 0))
    tref_mid = shared.tref_mid if shared.tref_mid is not None else np.zeros((1, tref.shape[1]))
    if module.USES_TASK and tref.shape != (shared.steps + 1, 9):
        raise LoopError(f"the task-space law {law!r} needs the task reference per sample, ({shared.steps + 1}, 9); "
                        f"got {tref.shape}")
    # (value, whether it is per point): run_batch's arguments in order
    args: list[tuple[Any, bool]] = [
        (law_index(law), False), (f(points.c_theta, float), True), (f(shared.p_theta, float), False),
        (f(points.x0, float), True), (shared.nz, False), (shared.steps, False), (float(shared.dt), False),
        (INTEGRATORS[options.integrator], False), (options.ratio, False), (f(shared.ref, float), False),
        (f(shared.ref_mid, float), False), (bool(shared.sinusoid), False), (f(points.amp, float), True),
        (f(points.omega, float), True), (f(phase, float), False), (f(offset, float), False),
        (f(shared.dist, float), False), (f(shared.dist_mid, float), False), (f(points.dscale, float), True),
        (f(shared.meas, float), False), (f(points.kp, float), True), (f(points.kd, float), True),
        (f(points.ki, float), True), (f(points.ko, float), True), (f(points.kb, float), True),
        (f(points.lim, float), True), (options.saturate, False), (ANTI_WINDUP[options.anti_windup], False),
        (options.feedforward, False), (options.tool_force, False), (options.lossy, False),
        (f(shared.damping, float), False), (f(shared.friction, float), False), (float(shared.inv_eps), False),
        (float(shared.band), False), (int(shared.k_settle), False), (bool(record), False), (rec, True),
        (met, True), (f(basis, np.int64), False), (f(lp, float), True), (f(p_payload, float), True),
        (k_payload, False), (f(tref, float), False), (f(tref_mid, float), False), (n_frames, False),
        (task_rows, False),
    ]
    with bound.reporting(batch=N > 1):
        if N == 1:  # the per-point function itself: what run_batch runs for each point
            counts[0] = bound.run_one(*(value[0] if per_point else value for value, per_point in args))
        else:
            bound.run_batch(*(value for value, _ in args), counts)
    return (rec if record else None), met, counts


def rejection_times(last_out: FloatArray, steps: int, dt: float, k_event: int | IntArray, hold: float) -> FloatArray:
    """The rejection time [s] per point from the last sample out of the band: its one definition.

    The streamed metric (:func:`lapgrasp.loop.core.metrics_sample`) is the last sample ``k`` at which
    ``max_i |e_i| > band`` (``MET_LAST_OUT``); the error enters the band for good at ``k_in = last_out + 1``,
    or at the event if that is later. It is *settled* if it then stays within the band to the run's end
    through at least the last ``hold`` of the run, that is from sample ``ceil((1 - hold) steps)`` on (the
    window "error after settling" reads by default). The rejection time is ``(k_in - k_event) dt``, the time
    from the event (a payload's grasp, a step disturbance's onset; sample 0 without) to that entry, and
    ``inf`` ("not settled") if the error is out of the band anywhere in the hold window, or if the run after
    the event is shorter than it. A dip of a residual into the band near the end is therefore not settling.

    Args:
        last_out: The last sample with the error out of the band per point (``-1``: never), ``(N,)``.
        steps: The number of plant steps of the run (its samples are ``0 .. steps``).
        dt: The sample spacing [s].
        k_event: The sample the rejection time counts from (0: the start), a scalar or per point ``(N,)``.
        hold: The fraction of the run, at its end, the error must stay within the band through, in
            ``[0, 1]`` (every caller's default is :data:`lapgrasp.results.DEFAULT_HOLD`).

    Returns:
        The rejection time [s] per point, ``inf`` where the error did not settle.

    Raises:
        LapgraspError: ``hold`` is not a fraction in ``[0, 1]``.
    """
    if not 0.0 <= hold <= 1.0:
        raise LapgraspError(f"the rejection time's hold is a fraction of the run in [0, 1], got {hold!r}")
    last_out = np.asarray(last_out, dtype=float)
    event = np.broadcast_to(np.asarray(k_event, dtype=float), last_out.shape)
    k_in = np.maximum(last_out + 1.0, event)
    k_hold = math.ceil((1.0 - hold) * steps - 1e-9)  # the first sample of the hold window
    return cast("FloatArray", np.where(k_in <= k_hold, (k_in - event) * dt, math.inf))


def finish_metrics(met: FloatArray, counts: IntArray, n: int, dt: float, steps: int, *,
                   hold: float, task: bool = False, k_event: int | IntArray = 0) -> dict[str, FloatArray]:
    """The metrics of :meth:`lapgrasp.results.SimulationResult.metrics` from the streamed sums, per point.

    A point that diverged gets ``nan``, and so do the RCM's metrics of a run without an RCM. The rejection
    time is :func:`rejection_times`'s.

    Args:
        met: The streamed metrics, ``(N, MET_SIZE)``.
        counts: The samples each point ran, ``(N,)``.
        n: The number of joints.
        dt: The sample spacing [s].
        steps: The number of plant steps of the run.
        hold: The fraction of the run the error must end within the band for (:func:`rejection_times`;
            :data:`lapgrasp.results.DEFAULT_HOLD` by default).
        task: The run's law is a task-space one; its :data:`TASK_METRICS` follow.
        k_event: The sample the rejection time counts from (a grasp, a disturbance's onset; 0: the start), a
            scalar or per point ``(N,)``.
    """
    samples = counts.astype(float)
    rejection = rejection_times(met[:, core.MET_LAST_OUT], steps, dt, k_event, hold)
    diverged = (met[:, core.MET_DIVERGED] >= 0) | (counts < steps + 1)
    out = {
        "rms_error": np.sqrt(met[:, core.MET_SQ] / (samples * n)),
        "max_error": met[:, core.MET_MAX],
        "error_after_settling": met[:, core.MET_SETTLED],
        "rejection_time": rejection,
        "control_energy": met[:, core.MET_ENERGY],
        "feedback_energy": met[:, core.MET_FEEDBACK],
        "peak_torque": met[:, core.MET_PEAK],
        "saturated_fraction": met[:, core.MET_SATURATED] / samples,
    }
    if task:
        rcm = met[:, core.MET_RCM_MAX] >= 0
        out |= {
            "tip_rms_error": np.sqrt(met[:, core.MET_TIP_SQ] / samples),
            "tip_max_error": met[:, core.MET_TIP_MAX],
            "tip_error_after_settling": met[:, core.MET_TIP_SETTLED],
            "rcm_rms_error": np.where(rcm, np.sqrt(met[:, core.MET_RCM_SQ] / samples), math.nan),
            "rcm_max_error": np.where(rcm, met[:, core.MET_RCM_MAX], math.nan),
        }
    return {k: np.where(diverged, math.nan, v) for k, v in out.items()}


#: A task-space run's metrics past the joint ones: the tip error |x_d - x| and the RCM error, in metres.
TASK_METRICS = ("tip_rms_error", "tip_max_error", "tip_error_after_settling", "rcm_rms_error", "rcm_max_error")


def _metrics_of_samples(q: FloatArray, v: FloatArray, qd: FloatArray, u: FloatArray, uff: FloatArray,
                        lim: FloatArray, saturate: bool,  # noqa: FBT001 - numba-compiled, called positionally
                        dt: float, band: float, k_settle: int, tip_error: FloatArray, rcm: FloatArray,
                        met: FloatArray) -> None:
    """:func:`lapgrasp.loop.core.metrics_sample` over recorded samples: a run's metrics, after the fact.

    And :func:`~lapgrasp.loop.core.task_metrics_sample` over ``tip_error`` and ``rcm`` if they have rows.
    """
    for i in range(MET_SIZE):  # core's names: this function runs with core's globals
        met[i] = 0.0
    met[MET_LAST_OUT] = -1.0
    met[MET_DIVERGED] = -1.0
    met[MET_NONFINITE] = -1.0
    met[MET_RCM_MAX] = -1.0
    for k in range(q.shape[0]):
        metrics_sample(met, k, dt, qd[k], q[k], v[k], u[k], uff[k], lim, saturate, band, k_settle)
        if tip_error.shape[0] > 0:
            task_metrics_sample(met, k, tip_error[k, 0], tip_error[k, 1], tip_error[k, 2], rcm[k], k_settle)


@functools.lru_cache(maxsize=1)
def _compiled_metrics() -> Callable[..., None]:
    import numba

    namespace = dict(vars(core))
    for name in ("metrics_sample", "task_metrics_sample"):
        namespace[name] = numba.njit(types.FunctionType(getattr(core, name).__code__, namespace, name))
    # numba's stubs resolve njit(function) to njit(signature), which returns a decorator (Signature is Any there)
    return cast("Callable[..., None]",
                numba.njit(types.FunctionType(_metrics_of_samples.__code__, namespace, "metrics_of_samples")))


def metrics_of(q: FloatArray, v: FloatArray, q_ref: FloatArray, tau: FloatArray, tau_ff: FloatArray,
               limit: FloatArray | None, dt: float, band: float, k_settle: int,
               tip_error: FloatArray | None = None, rcm_error: FloatArray | None = None, *,
               hold: float, k_event: int = 0) -> dict[str, float]:
    """The metrics of recorded samples ``(T, n)``, by the same arithmetic the loop streams (one definition).

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        q_ref: Reference position [rad] (the error is ``q_ref - q``).
        tau: The applied torque [N m].
        tau_ff: The torque of exact tracking [N m].
        limit: The effort limits the run saturated at, or ``None``.
        dt: The sample spacing [s].
        band: The rejection band [rad].
        k_settle: The first settled sample.
        tip_error: A task-space run's tip error ``x_d - x`` ``(T, 3)`` [m]: its :data:`TASK_METRICS` follow.
        rcm_error: A task-space run's RCM error ``(T,)`` [m] (``None`` for no RCM).
        hold: The fraction of the run the error must end within the band for (:func:`rejection_times`;
            :data:`lapgrasp.results.DEFAULT_HOLD` by default).
        k_event: The sample the rejection time counts from (a grasp, a disturbance's onset; 0: the start).
    """
    f = np.ascontiguousarray
    n = q.shape[1]
    met = np.zeros((1, core.MET_SIZE))
    saturate = limit is not None
    lim = f(limit if saturate else np.full(n, np.inf), float)
    task = tip_error is not None
    tip = f(tip_error if task else np.zeros((0, 3)), float)
    rcm = f(rcm_error if rcm_error is not None else np.full(tip.shape[0], math.nan), float)
    _compiled_metrics()(f(q, float), f(v, float), f(q_ref, float), f(tau, float), f(tau_ff, float), lim, saturate,
                        float(dt), float(band), int(k_settle), tip, rcm, met[0])
    out = finish_metrics(met, np.array([q.shape[0]]), n, dt, q.shape[0] - 1, task=task, k_event=k_event, hold=hold)
    return {key: float(value[0]) for key, value in out.items()}
