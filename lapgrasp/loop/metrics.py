"""The loop's metrics after the run: from the streamed sums (:func:`finish_metrics`) or from recorded samples.

The arithmetic of a sample is :func:`lapgrasp.loop.core.metrics_sample`'s, one definition for the loop's
streamed metrics and for :func:`metrics_of`.
"""

from __future__ import annotations

import functools
import math
import types
from typing import TYPE_CHECKING, cast

import numpy as np

from ..exceptions import LapgraspError
from . import core

if TYPE_CHECKING:
    from collections.abc import Callable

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
