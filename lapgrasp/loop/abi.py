"""What a caller hands the loop (:class:`Shared`, :class:`Points`), the bound loop, and :func:`run`.

:func:`run` packs a run's inputs into the few arrays and tuples :func:`lapgrasp.loop.core.run` takes, and
calls the loop built for the run's :class:`~lapgrasp.loop.options.Variant` (its law and sizes; the
options travel with the inputs),
which the :class:`BoundLoop` compiles, loads or, on the reference back-end, binds on first use.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._cache import numba_index_exists, reporting_compile
from ..exceptions import LoopError
from . import core
from .components import check_plant
from .inputs import POINT_INPUTS, SHARED_INPUTS, pack
from .laws import law_module
from .layout import record_width
from .options import Variant, options_tuple

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from .._typing import FloatArray, IntArray
    from .options import LoopOptions

    #: A variant's ``(run, run_batch)``: :func:`lapgrasp.loop.core.run` and ``run_batch``, bound.
    Entries = tuple[Callable[..., int], Callable[..., None]]


@dataclass(frozen=True)
class BoundLoop:
    """The loop on two models, bound: the loop of each variant a run asks for is built on first use.

    Attributes:
        build: The ``(run, run_batch)`` of a variant: compiled or loaded (``"compiled"``), or core.py's
            functions on Pinocchio with the variant's names bound (``"reference"``).
        backend: ``"compiled"`` or ``"reference"``.
        key: The compiled loops' key of the two models' geometry (a hash); empty on the reference back-end.
        folder: The cache folder the loops are compiled into (``None``: in memory, or the reference back-end).
        nv: The models' number of joints, for the compile's message.
    """

    build: Callable[[Variant], Entries]
    backend: str
    key: str = ""
    folder: Path | None = None
    nv: int = 0
    _built: dict[Variant, Entries] = field(default_factory=dict, init=False, repr=False, compare=False)

    def entries(self, variant: Variant) -> Entries:
        """The ``(run, run_batch)`` of ``variant``, built once.

        Args:
            variant: What the loop is built for.
        """
        if variant not in self._built:
            self._built[variant] = self.build(variant)
        return self._built[variant]

    def reporting(self, dispatcher: Any, *, batch: bool) -> contextlib.AbstractContextManager[None]:
        """Around a call of ``dispatcher`` (``run_batch`` if ``batch``): a cold compile says so, with its time.

        Args:
            dispatcher: The entry about to run.
            batch: It is ``run_batch``.
        """
        if self.backend != "compiled" or getattr(dispatcher, "overloads", True) or \
                (self.folder is not None and numba_index_exists(dispatcher)):
            return contextlib.nullcontext()  # compiled or loaded already, or loaded from the cache now
        what = f"the closed loop{' of a batch' if batch else ''} for {self.nv}-dof models"
        return reporting_compile(what, self.folder, 4 + self.nv)  # a rule of thumb: 6 s at 2 dof, 10 at 6


@dataclass
class Points:
    """What varies from point to point of a batch, one row per point (N rows).

    Attributes:
        x0: Initial ``q``, ``v``, the law's state ``z`` and the plant components' state ``x``,
            ``(N, 2 n + nz + nx)``.
        kp, kd, ki, ko, kb, lim: Gains, observer gain, back-calculation gain and effort limits, ``(N, n)``.
        dscale: Disturbance scale, ``(N,)``.
        c_theta: The controller's inertial parameters per point (model error), ``(N, parameters)``
            (:func:`lapgrasp.codegen.inertial_parameters`; any width on the reference back-end).
        amp, omega: Amplitude and frequency of a sinusoid reference evaluated in the loop, ``(N, n)``
            (used only with ``Shared.sinusoid``).
        pp: The plant components' parameters, slot by slot, ``(N, P)`` (:mod:`lapgrasp.loop.components`).
        lp: The law's own parameters, ``(N, m)`` (the adaptive law's Gamma and bounds; ``m = 0`` for most).
        p_payload: The plant's parameters once it holds a payload (``Shared.k_payload``; the plant's own
            without one), ``(N, parameters)``.

    Their shapes and the arguments they are packed into are declared in :data:`lapgrasp.loop.inputs.POINT_INPUTS`.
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
    pp: FloatArray
    lp: FloatArray
    p_payload: FloatArray

    @property
    def N(self) -> int:  # noqa: N802 - the batch size's usual name
        """The number of points."""
        return int(self.kp.shape[0])


@dataclass
class Shared:
    """What every point of a batch shares.

    The plant's parameters and components, reference, disturbance, metrics band; a regressor law's base
    columns (``basis``); the sample at which the plant grasps its payload (``k_payload``, default never); a
    task-space law's reference ``(x_d, v_d, a_d)`` per sample and at the midpoints (``tref``, ``tref_mid``,
    ``(steps + 1, 9)`` and ``(steps, 9)``).

    Attributes:
        p_theta: The plant's inertial parameters (:func:`lapgrasp.codegen.inertial_parameters`).
        plant: The plant's components in slot order, each ``(file name, state size, parameter count)``, the
            rigid body's first (:mod:`lapgrasp.loop.components`); their parameters are per point (``Points.pp``).
        nz: Size of the law's internal state.
        steps: Number of plant steps.
        dt: The length of a step [s].
        ref: The joint reference ``(q_d, v_d, a_d)`` per sample, ``(steps + 1, 3 n)``.
        ref_mid: The joint reference at the midpoints, ``(steps, 3 n)`` (RK4).
        dist: The disturbance per sample: a joint torque (n) [N m] or, with a tool force, a world force (3) [N].
        dist_mid: The disturbance at the midpoints (RK4).
        meas: The measured disturbance per sample (feed-forward), ``(steps + 1, n)`` [N m].
        inv_eps: ``1 / eps`` of a regressor law's friction columns ``tanh(v / eps)`` [s/rad].
        band: The rejection band of the metrics [rad].
        k_settle: The first sample that counts as settled.
        sinusoid: Evaluate the reference ``offset + amp sin(omega t + phase)`` in the loop instead of ``ref``.
        phase: The sinusoid's phase per joint [rad]; default zero.
        offset: The sinusoid's offset per joint [rad]; default zero.
        basis: A regressor law's base columns among the controller's parameters; default none.
        k_payload: The sample at which the plant grasps its payload; default never.
        tref: A task-space law's reference ``(x_d, v_d, a_d)`` per sample, ``(steps + 1, 9)``.
        tref_mid: The task reference at the midpoints, ``(steps, 9)``.

    Their shapes and the arguments they are packed into are declared in :data:`lapgrasp.loop.inputs.SHARED_INPUTS`.
    """

    p_theta: FloatArray
    plant: tuple[tuple[str, int, int], ...]
    nz: int
    steps: int
    dt: float
    ref: FloatArray
    ref_mid: FloatArray
    dist: FloatArray
    dist_mid: FloatArray
    meas: FloatArray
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


def shared_values(shared: Shared, ratio: int) -> dict[str, Any]:
    """Every input of :data:`~lapgrasp.loop.inputs.SHARED_INPUTS` from ``shared``, its defaults filled in.

    Args:
        shared: What every point shares.
        ratio: The control ratio (0: continuous).
    """
    n = shared.ref.shape[1] // 3
    tref = shared.tref if shared.tref is not None else np.zeros((1, 0))
    return {**{item.name: getattr(shared, item.name, None) for item in SHARED_INPUTS},
            "basis": shared.basis if shared.basis is not None else np.zeros(0, dtype=np.int64),
            "phase": shared.phase if shared.phase is not None else np.zeros(n),
            "offset": shared.offset if shared.offset is not None else np.zeros(n),
            "tref": tref, "tref_mid": shared.tref_mid if shared.tref_mid is not None else np.zeros((1, tref.shape[1])),
            "k_payload": shared.steps + 1 if shared.k_payload is None else shared.k_payload, "ratio": ratio}


def run(bound: BoundLoop, law: str, options: LoopOptions, shared: Shared, points: Points, *,
        record: bool = False) -> tuple[FloatArray | None, FloatArray, IntArray]:
    """Run N closed loops (N = 1 for a single simulation) in one call of the loop built for this run.

    The loop is :func:`lapgrasp.loop.core.run_batch` (or, for N = 1, :func:`~lapgrasp.loop.core.run`) for
    the run's :class:`~lapgrasp.loop.options.Variant`: the law and the sizes. The options, ``record`` and
    whether the reference is a sinusoid are run-time inputs (:func:`lapgrasp.loop.options.options_tuple`).
    The first run of a variant compiles it (or loads it from the cache).

    Args:
        bound: The loop on the two models (:func:`lapgrasp.loop.bind`).
        law: The law file (``"pd"``, ``"integral"``, ...).
        options: The loop's options, validated.
        shared: What every point shares.
        points: What varies from point to point.
        record: Record every sample of every point.

    Returns:
        ``(records, metrics, counts)``: records ``(N, steps + 1, 9 n + nz + nx)`` (a task-space law: ``+ 4``,
        the tip and the RCM error) if ``record`` else ``None``; the streamed metrics ``(N, MET_SIZE)``; the
        samples each point ran (fewer than ``steps + 1`` if it diverged).
    """
    n = points.kp.shape[1]
    N = points.N
    module = law_module(law)
    if module.USES_TASK and (shared.tref is None or shared.tref.shape != (shared.steps + 1, 9)):
        got = None if shared.tref is None else shared.tref.shape
        raise LoopError(f"the task-space law {law!r} needs the task reference per sample, ({shared.steps + 1}, 9); "
                        f"got {got}")
    check_plant(shared.plant)
    variant = Variant(law, n, shared.nz, shared.plant)
    nx, n_pp = variant.nx, sum(c[2] for c in shared.plant)
    # q, v, a, u, z, x, d, q_d, v_d, a_d, u_ff, and a task-space law's tip and RCM error
    width = record_width(n, shared.nz, task=bool(module.USES_TASK), nx=nx)
    rec = np.full((N, shared.steps + 1 if record else 1, width), math.nan)
    met = np.zeros((N, core.MET_SIZE))
    counts = np.zeros(N, dtype=np.int64)
    # the inputs as the tables declare them (lapgrasp.loop.inputs): checked by name, packed in core.run's order
    sizes = {"n": n, "nz": shared.nz, "nx": nx, "pp": n_pp, "p_theta": int(np.size(shared.p_theta)),
             "steps": shared.steps}
    per_point = pack(POINT_INPUTS, {item.name: getattr(points, item.name) for item in POINT_INPUTS}, sizes, points=N)
    packed: core.SharedInputs = (*pack(SHARED_INPUTS, shared_values(shared, options.ratio), sizes),  # type: ignore[assignment]
                                 options_tuple(options, sinusoid=bool(shared.sinusoid), record=record))
    run_one, run_batch = bound.entries(variant)
    if N == 1:  # the per-point function itself: what run_batch runs for each point
        with bound.reporting(run_one, batch=False):
            counts[0] = run_one(*(x[0] for x in per_point[:-1]), float(per_point[-1][0]), packed, rec[0], met[0])
    else:
        with bound.reporting(run_batch, batch=True):
            run_batch(*per_point, packed, rec, met, counts)
    return (rec if record else None), met, counts
