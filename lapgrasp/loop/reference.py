"""The reference back-end: core.py's code run as Python, on Pinocchio's own algorithms.

:func:`reference_loop` binds, per :class:`~lapgrasp.loop.options.Variant`, the names core.py reads: the law's
functions (its Python, as written), the variant's constants, and the dynamics as Pinocchio's ``rnea``,
``crba``, ``aba`` (a Cholesky solve on mimic models), ``computeCoriolisMatrix``,
``computeGeneralizedGravity`` and ``computeFrameJacobian`` (:func:`reference_dynamics`). Slow and complete:
the executable definition of the loop, which the compiled back-end is held to.
"""

from __future__ import annotations

import types
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from . import core, laws
from .abi import BoundLoop
from .components import COMPONENT_FUNCTIONS, MAX_COMPONENTS, SENSE_FUNCTION, nothing, slot_functions
from .laws import law_functions
from .options import Variant

if TYPE_CHECKING:
    from collections.abc import Callable

    from .._typing import FloatArray, IntArray
    from .abi import Entries

    #: A model's (model, data) for the parameters ``theta`` (:func:`reference_dynamics`).
    _ModelOf = Callable[[FloatArray], tuple[pin.Model, pin.Data]]

#: The functions of core.py, bound anew per variant (callees first).
FUNCTIONS = ("regressor_by_columns", "control", "plant_force", "measured", "plant_rate", "plant", "metrics_sample",
             "task_metrics_sample", "task_sample", "reference_at", "integrate", "run", "run_batch")


def no_output(K: FloatArray, lp: FloatArray, y: FloatArray) -> None:
    """``law_output`` of a law without a task: typed like a task-space law's, never called.

    Args:
        K: The task kinematics.
        lp: The law's own parameters.
        y: The measured task, untouched.
    """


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


def namespace_of(variant: Variant, dynamics: dict[str, Callable[..., None]]) -> dict[str, Any]:
    """core.py's functions with ``variant``'s names and ``dynamics`` bound: the same code objects, new globals.

    Args:
        variant: What the loop runs: its law's functions and its constants are bound.
        dynamics: The dynamics names (:func:`reference_dynamics`).
    """
    namespace: dict[str, Any] = dict(vars(core))
    namespace["law_output"] = no_output
    namespace.update(law_functions(variant.law))
    for slot in range(MAX_COMPONENTS):
        if slot < len(variant.components):
            namespace.update(slot_functions(slot, variant.components[slot][0]))
        for f in (*COMPONENT_FUNCTIONS, SENSE_FUNCTION):  # an empty slot, or a component that senses nothing
            namespace.setdefault(f"pc{slot}_{f}", nothing)
    namespace.update(variant.constants())
    namespace.update(dynamics)
    namespace["prange"] = range
    for name in FUNCTIONS:
        namespace[name] = types.FunctionType(getattr(core, name).__code__, namespace, name)
    return namespace


def reference_loop(controller_model: pin.Model, plant_model: pin.Model, tool_frame: int,
                   task_frames: tuple[int, ...] = ()) -> BoundLoop:
    """The loop on Pinocchio for the two models: every variant's ``(run, run_batch)`` as Python.

    Args:
        controller_model: The controller's model.
        plant_model: The plant's model.
        tool_frame: The frame of ``p_jacobian``.
        task_frames: A task-space law's frames (ids on the controller's model).
    """
    dynamics = reference_dynamics(controller_model, plant_model, tool_frame, task_frames)

    def build(variant: Variant) -> Entries:
        namespace = namespace_of(variant, dynamics)
        return namespace["run"], namespace["run_batch"]

    return BoundLoop(build, "reference")


def reference_control(controller_model: pin.Model, task_frames: tuple[int, ...] = ()) -> Callable[..., None]:
    """:func:`lapgrasp.loop.core.control` on Pinocchio for ``controller_model``: one evaluation of a law.

    As :meth:`lapgrasp.controllers.Controller.evaluate` calls it: the law's index and the options are
    arguments here; the law's functions and constants are bound once per (law, sizes), the options passed
    at run time as the loop passes them.

    Args:
        controller_model: The controller's model.
        task_frames: A task-space law's frames (ids on ``controller_model``).
    """
    dynamics = reference_dynamics(controller_model, controller_model, 0, task_frames)
    controls: dict[tuple[Any, ...], Callable[..., None]] = {}

    def control(law: int, c_theta: FloatArray, basis: IntArray, lp: FloatArray, q: FloatArray, v: FloatArray,
                z: FloatArray, qd: FloatArray, vd: FloatArray, ad: FloatArray, dm: FloatArray, kp: FloatArray,
                kd: FloatArray, ki: FloatArray, ko: FloatArray, kb: FloatArray, lim: FloatArray,
                saturate: bool, anti_windup: int, feedforward: bool,  # noqa: FBT001 - evaluate's positional call
                inv_eps: float, scratch: FloatArray, work: FloatArray, M: FloatArray, Y: FloatArray,
                unit: FloatArray, K: FloatArray, tw: FloatArray, u: FloatArray, zdot: FloatArray) -> None:
        """The command ``u`` and the rate ``zdot`` of law ``law`` at one state (:func:`lapgrasp.loop.core.control`).

        Args:
            law: The law's index in :data:`lapgrasp.loop.LAWS`.
            c_theta: The controller's inertial parameters (empty: the model's own).
            basis: A regressor law's base columns.
            lp: The law's own parameters.
            q: Position [rad].
            v: Velocity [rad/s].
            z: The law's internal state.
            qd: Reference position [rad].
            vd: Reference velocity [rad/s].
            ad: Reference acceleration [rad/s^2].
            dm: The measured disturbance [N m], subtracted with ``feedforward``.
            kp: Position gain per joint.
            kd: Velocity gain per joint.
            ki: Integral gain per joint.
            ko: Observer gain per joint [1/s].
            kb: Back-calculation gain per joint.
            lim: Effort limits per joint [N m].
            saturate: Clip the command at ``lim``.
            anti_windup: ``AW_*`` of :mod:`lapgrasp.loop.core`.
            feedforward: Subtract ``dm`` from the command.
            inv_eps: ``1 / eps`` of the friction column ``tanh(v / eps)`` [s/rad].
            scratch: Unused: :func:`lapgrasp.loop.core.control`'s work is its own ``w``.
            work: The regressor's ``(6, n)`` work.
            M: ``(n, n)``: ``M(q)``.
            Y: ``(n, p_b)``: the base regressor's columns.
            unit: The regressor's parameter vector.
            K: The task kinematics of the law's frames.
            tw: The task work (row 0: the task reference).
            u: Written: the applied command [N m].
            zdot: Written: the rate of ``z``.
        """
        n, nz = q.shape[0], z.shape[0]
        key = (law, n, nz)
        if key not in controls:
            controls[key] = namespace_of(Variant(laws.LAWS[law], n, nz), dynamics)["control"]
        opts = (core.RK4, int(saturate), int(anti_windup), int(feedforward), 0, 0, 0)
        w = np.zeros((core.W_SIZE, n))
        w[core.W_QD], w[core.W_VD], w[core.W_AD], w[core.W_DM] = qd, vd, ad, dm
        gains = np.zeros((core.G_SIZE, n))
        gains[core.G_KP], gains[core.G_KD], gains[core.G_KI] = kp, kd, ki
        gains[core.G_KO], gains[core.G_KB], gains[core.G_LIM] = ko, kb, lim
        controls[key](c_theta, basis, lp, q, v, z, gains, inv_eps, w, (M, Y, unit, work, K, tw), opts, u, zdot)

    return control
