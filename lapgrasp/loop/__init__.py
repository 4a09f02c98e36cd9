"""The closed loop's back-ends: one loop (:mod:`lapgrasp.loop.core`), bound to a law and two models.

``bind(law, controller_model, plant_model, tool_frame, backend)`` returns a
:class:`BoundLoop` whose ``run`` is :func:`lapgrasp.loop.core.run` with the
names it calls bound:

- ``"reference"``: Pinocchio's ``rnea``, ``crba``, ``aba`` (a Cholesky solve on
  mimic models), ``computeCoriolisMatrix``, ``computeGeneralizedGravity`` and
  ``computeFrameJacobian``, every step, and the law's functions as Python.
  Slow and complete: the executable definition.
- ``"compiled"``: the straight-line dynamics generated from the same models
  (:mod:`lapgrasp.codegen`), and the loop and the law compiled with numba into
  a module cached on disk under a key that hashes the loop's, the law's and
  the dynamics' sources (:func:`compiled_loop`). The dynamics' sources hold
  the models' geometry only; their inertial parameters are the runtime
  arguments ``c_theta`` and ``p_theta`` of :func:`run`
  (:func:`lapgrasp.codegen.inertial_parameters`), so a controller on a
  scaled or mismatched model compiles nothing new.

:class:`LoopOptions` declares the loop's options once and validates them
once; both back-ends take them as runtime values.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import math
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..exceptions import LapgraspError
from . import core

BACKENDS = ("compiled", "reference")
INTEGRATORS = {"euler": core.EULER, "rk4": core.RK4}
ANTI_WINDUP = {None: core.AW_NONE, "conditional": core.AW_CONDITIONAL, "back-calculation": core.AW_BACK_CALCULATION}


class LoopError(LapgraspError, ValueError):
    """Loop options that do not fit together, or a back-end that cannot run them."""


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

    def validate(self, nz: int) -> LoopOptions:
        """Raise :class:`LoopError` naming the first option that does not fit; return ``self``."""
        if self.integrator not in INTEGRATORS:
            raise LoopError(f"integrator {self.integrator!r} is unknown; choose one of {', '.join(INTEGRATORS)}")
        if isinstance(self.ratio, bool) or not isinstance(self.ratio, int) or self.ratio < 0:
            raise LoopError(f"the control ratio must be a whole number of plant steps >= 0, got {self.ratio!r}")
        if self.anti_windup not in ANTI_WINDUP:
            raise LoopError(f"anti_windup {self.anti_windup!r} is unknown; choose one of conditional, "
                            "back-calculation (or None)")
        if self.anti_windup is not None and not (self.saturate and nz):
            raise LoopError("anti_windup needs a law with an internal state and saturate=True")
        if self.backend not in BACKENDS:
            raise LoopError(f"backend {self.backend!r} is unknown; choose one of {', '.join(BACKENDS)}")
        return self


def no_jacobian(theta, q, J):
    """The tool Jacobian of a loop without a tool force: typed like a real one, never called."""
    J[:, :] = 0.0


def law_module(name: str) -> types.ModuleType:
    """The law file ``lapgrasp.controllers.<name>``."""
    return importlib.import_module(f"lapgrasp.controllers.{name}")


def _law_bindings(law: types.ModuleType) -> dict[str, Any]:
    return {"law_acceleration": law.acceleration, "law_command": law.command, "law_rate": law.rate,
            "LAW_USES_MASS": bool(law.USES_MASS), "LAW_USES_MOMENTUM": bool(law.USES_MOMENTUM)}


def _symmetric(upper: np.ndarray) -> np.ndarray:
    """M from CRBA's upper triangle, the one every Pinocchio version fills."""
    return np.triu(upper) + np.triu(upper, 1).T


def reference_dynamics(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int) -> dict[str, Any]:
    """The loop's dynamics names bound to Pinocchio's own algorithms (a fresh Data each).

    Each takes the ``theta`` the loop passes first, and ignores it: it holds its model.
    """
    from ..model import forward_dynamics_function

    cdata, pdata = controller_model.createData(), plant_model.createData()
    forward = forward_dynamics_function(plant_model)

    def c_rnea(theta, q, v, a, tau):
        tau[:] = pin.rnea(controller_model, cdata, q, v, a)

    def c_crba(theta, q, M):
        M[:, :] = _symmetric(pin.crba(controller_model, cdata, q))

    def c_momentum(theta, q, v, p, ctv, g):
        p[:] = _symmetric(pin.crba(controller_model, cdata, q)) @ v
        ctv[:] = pin.computeCoriolisMatrix(controller_model, cdata, q, v).T @ v
        g[:] = pin.computeGeneralizedGravity(controller_model, cdata, q)

    def p_aba(theta, q, v, tau, a):
        a[:] = forward(plant_model, pdata, q, v, tau)

    def p_jacobian(theta, q, J):
        J[:, :] = pin.computeFrameJacobian(plant_model, pdata, q, tool_frame, pin.LOCAL_WORLD_ALIGNED)[:3]

    return {"c_rnea": c_rnea, "c_crba": c_crba, "c_momentum": c_momentum, "p_aba": p_aba, "p_jacobian": p_jacobian}


@dataclass(frozen=True)
class BoundLoop:
    """:func:`lapgrasp.loop.core.run` with its names bound; ``run(...)`` has the same signature."""

    run: Any
    backend: str
    key: str = ""


def _reference_loop(law: types.ModuleType, controller_model: pin.Model, plant_model: pin.Model,
                    tool_frame: int) -> BoundLoop:
    namespace: dict[str, Any] = dict(vars(core))
    namespace.update(_law_bindings(law))
    namespace.update(reference_dynamics(controller_model, plant_model, tool_frame))
    for name in ("control", "plant", "run"):  # the same code objects, with this namespace as globals
        namespace[name] = types.FunctionType(getattr(core, name).__code__, namespace, name)
    return BoundLoop(namespace["run"], "reference")


_LOOP_VERSION = "1"
_LOADED: dict[str, BoundLoop] = {}


def _core_body() -> str:
    """core.py without its module docstring, to paste under a generated header."""
    source = inspect.getsource(core)
    tree_start = source.index('"""', 3) + 3  # after the closing quotes of the docstring
    return source[tree_start:]


def compiled_loop(law: types.ModuleType, controller_model: pin.Model, plant_model: pin.Model,
                  tool_frame: int, cache_dir: Path | None = None) -> BoundLoop:
    """The loop compiled with numba for ``law`` and the two models' geometry, from the disk cache when it is there.

    The module written is ``core.py`` under a header that binds the generated
    dynamics and the law; its name hashes every source that goes into it, so
    an edit to the loop, the law or a model's geometry compiles a new one,
    never a stale one. The inertial parameters are not in it: the returned
    loop takes them (``c_theta``, ``p_theta``) and serves every model of the
    same geometry. A controller model of the plant's geometry shares the
    plant's dynamics module.
    """
    import numba

    from ..codegen import compile_dynamics, default_cache_dir
    from ..codegen.tree import read_tree
    from ..exceptions import FrameNotFound, ModelError

    frames = [tool_frame] if tool_frame else []
    pdyn = compile_dynamics(plant_model, frames=frames)
    try:
        same = plant_model is controller_model or read_tree(controller_model, frames) == read_tree(plant_model, frames)
    except (ModelError, FrameNotFound):  # no tool frame in the controller's model, or a joint generation refuses
        same = False
    cdyn = pdyn if same else compile_dynamics(controller_model)
    body = _core_body()
    law_source = inspect.getsource(law)
    h = hashlib.sha256()
    for part in (_LOOP_VERSION, numba.__version__, body, law.__name__, law_source, cdyn.key, pdyn.key,
                 str(tool_frame)):
        h.update(part.encode())
        h.update(b"\0")
    key = h.hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key]
    name = f"lapgrasp_loop_{law.__name__.rsplit('.', 1)[-1]}_{key}"
    header = (f'"""Generated by lapgrasp.loop: the closed loop of {law.__name__} (do not edit)."""\n'
              "# The names below are bound before this module runs: c_rnea, c_crba, c_momentum, p_aba,\n"
              "# p_jacobian (generated dynamics, theta first), _law (the law module), numba.\n")
    jit = "\n".join(f"{fn} = numba.njit(cache=_CACHE)({fn})" for fn in ("control", "plant", "run"))
    law_jit = "\n".join(f"{dst} = numba.njit(cache=_CACHE)(_law.{src})" for dst, src in
                        (("law_acceleration", "acceleration"), ("law_command", "command"), ("law_rate", "rate")))
    source = f"{header}\n{law_jit}\nLAW_USES_MASS = {bool(law.USES_MASS)}\n" \
             f"LAW_USES_MOMENTUM = {bool(law.USES_MOMENTUM)}\n{body}\n\n{jit}\n"
    frame = pdyn.frame(tool_frame).jacobian if tool_frame else numba.njit(cache=True)(no_jacobian)
    bindings = {"c_rnea": cdyn.rnea, "c_crba": cdyn.crba, "c_momentum": cdyn.momentum_terms, "p_aba": pdyn.aba,
                "p_jacobian": frame, "_law": law, "numba": numba}
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    path = folder / f"{name}.py"
    cache = True
    try:
        if not path.is_file() or path.read_text(encoding="utf-8") != source:
            from .._io import atomic_write_text

            atomic_write_text(path, source)
    except OSError:
        cache = False
    module = types.ModuleType(name)
    module.__dict__.update(bindings, _CACHE=cache, __file__=str(path) if cache else f"<{name}>")
    if cache:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        module.__dict__.update(bindings, _CACHE=True)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    else:
        exec(compile(source, f"<{name}>", "exec"), module.__dict__)  # noqa: S102 - our own core.py
    bound = BoundLoop(module.run, "compiled", key)
    _LOADED[key] = bound
    return bound


def bind(law: types.ModuleType, controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
         backend: str) -> BoundLoop:
    """The loop for ``law`` on the two models, on ``backend``."""
    if backend == "reference":
        return _reference_loop(law, controller_model, plant_model, tool_frame)
    return compiled_loop(law, controller_model, plant_model, tool_frame)


def run(bound: BoundLoop, options: LoopOptions, *, c_theta: np.ndarray, p_theta: np.ndarray,
        x0: np.ndarray, nz: int, steps: int, dt: float,
        ref: np.ndarray, ref_mid: np.ndarray, dist: np.ndarray, dist_mid: np.ndarray, meas: np.ndarray,
        kp: np.ndarray, kd: np.ndarray, ki: np.ndarray, ko: np.ndarray, kb: np.ndarray, lim: np.ndarray,
        damping: np.ndarray, friction: np.ndarray, inv_eps: float) -> tuple[np.ndarray, int]:
    """Run one closed loop; return the records ``(steps + 1, 5 n + nz)`` and how many were written.

    ``c_theta`` and ``p_theta`` are the inertial parameters of the controller's and the plant's models
    (:func:`lapgrasp.codegen.inertial_parameters`) on the compiled back-end; the reference ignores them.
    """
    n = kp.shape[0]
    rec = np.full((steps + 1, 5 * n + nz), math.nan)
    f = np.ascontiguousarray
    count = bound.run(f(c_theta, float).reshape(-1), f(p_theta, float).reshape(-1),
                      f(x0, float), nz, steps, float(dt), INTEGRATORS[options.integrator], options.ratio,
                      f(ref, float), f(ref_mid, float), f(dist, float), f(dist_mid, float), f(meas, float),
                      f(kp, float), f(kd, float), f(ki, float), f(ko, float), f(kb, float), f(lim, float),
                      options.saturate, ANTI_WINDUP[options.anti_windup], options.feedforward,
                      options.tool_force, options.lossy, f(damping, float), f(friction, float), float(inv_eps), rec)
    return rec, int(count)
