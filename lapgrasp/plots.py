"""Figures of simulation results (matplotlib, object-oriented: no pyplot state)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
from matplotlib.figure import Figure

from .exceptions import LapgraspError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from ._typing import FloatArray


class Run(Protocol):
    """What the figures read of a run: a :class:`lapgrasp.results.SimulationResult` is one.

    Named here, not imported: the results draw with this module, so it stays below them.
    """

    @property
    def t(self) -> np.ndarray:
        """Times [s], ``(T,)``."""

    @property
    def q(self) -> np.ndarray:
        """Position [rad], ``(T, n)``."""

    @property
    def q_ref(self) -> np.ndarray:
        """Reference position [rad], ``(T, n)``."""

    @property
    def error(self) -> np.ndarray:
        """``q_ref - q`` [rad], ``(T, n)``."""

    @property
    def tau(self) -> np.ndarray:
        """Torque applied [N m], ``(T, n)``."""

    @property
    def joint_names(self) -> Sequence[str]:
        """Names of the controlled joints."""

    @property
    def info(self) -> Mapping[str, Any]:
        """What ran (its ``description``, ``scenario`` and ``controller`` title a figure)."""

    def error_norm(self) -> np.ndarray:
        """``max_j |e_j(t)|`` [rad], ``(T,)``."""

    def control_energy(self) -> float:
        """``int |u|^2 dt`` [N^2 m^2 s]."""

    def feedback_energy(self) -> float:
        """``int |u - u_ff|^2 dt`` [N^2 m^2 s]."""

    def peak_torque(self) -> float:
        """Largest ``|u_j|`` [N m]."""



class TaskRun(Run, Protocol):
    """What the task-space figure (:func:`plot_task_result`) reads of a run besides :class:`Run`'s."""

    @property
    def tip(self) -> np.ndarray:
        """The tip's position [m], ``(T, 3)``."""

    @property
    def tip_ref(self) -> np.ndarray:
        """The task path [m], ``(T, 3)``."""

    @property
    def rcm_error(self) -> np.ndarray | None:
        """The distance [m] from the trocar to the instrument axis, ``(T,)``; ``None`` without an RCM."""

    @property
    def torque_limit(self) -> np.ndarray | None:
        """The limits [N m] its torques are judged against, ``(n,)``; ``None`` when it has none."""


def is_task_run(result: Run) -> bool:
    """Whether ``result`` is a task-space run (``info["task_space"]``) that :func:`plot_task_result` draws.

    Args:
        result: The run.
    """
    return bool(result.info.get("task_space")) and hasattr(result, "tip_ref")


def has_finite_mark(artist: Any) -> bool:
    """Whether ``artist`` (a line or a scatter) drew at least one finite point; other artists count as drawn.

    Args:
        artist: A matplotlib artist (a legend handle).
    """
    if hasattr(artist, "get_xydata"):
        data = np.asarray(artist.get_xydata(), dtype=float)
    elif hasattr(artist, "get_offsets"):
        data = np.asarray(artist.get_offsets(), dtype=float)
    else:
        return True
    return bool(data.size) and bool(np.isfinite(data).all(axis=-1).any())


def drawn_legend(ax: Axes, **kwargs: Any) -> None:
    """``ax.legend(**kwargs)`` of the artists that drew something: no entry without a mark.

    An artist whose every point is ``inf`` or ``nan`` draws nothing, and gets no entry.

    Args:
        ax: The axes.
        kwargs: For :meth:`~matplotlib.axes.Axes.legend`.
    """
    kept = [(h, label) for h, label in zip(*ax.get_legend_handles_labels(), strict=True) if has_finite_mark(h)]
    if kept:
        ax.legend([h for h, _ in kept], [label for _, label in kept], **kwargs)


#: The floor [rad] of log axes of an error: below it is round-off of the arithmetic, not signal.
ERROR_FLOOR = 1e-12
#: Dashes (and marker spacing) a series gets when it coincides with one drawn before it.
_COINCIDENT = ((0, (6, 3)), (0, (2, 2)), (0, (8, 2, 2, 2)), (0, (1, 3)))


def _alike(a: FloatArray, b: FloatArray, *, log: bool, tol: float) -> bool:
    """Whether two drawn series would look the same (see :func:`plot_series`)."""
    if log:
        return bool(np.allclose(np.log10(a), np.log10(b), rtol=0, atol=tol, equal_nan=True))
    return bool(np.allclose(a, b, rtol=0, atol=tol * float(np.nanmax(np.abs(a))), equal_nan=True))


def plot_series(ax: Axes, series: Sequence[tuple[str, Any, Any]], *, log: bool = False, floor: float = ERROR_FLOOR,
                tol: float = 2e-3, **kwargs: Any) -> None:
    """Draw ``(label, x, y)`` series; one that coincides with an earlier one is dashed, marked, and labelled so.

    Args:
        ax: The axes.
        series: ``(label, x, y)`` in drawing order.
        log: A log y axis, floored at ``floor`` (values below it are drawn at it, and the axis says so).
        floor: The floor of a log axis, in the unit of ``y`` (default :data:`ERROR_FLOOR`).
        tol: Two series coincide when they would look alike: their ``y`` agree to ``tol`` times the earlier
            one's largest ``|y|`` on a linear axis (about a line's width), or to ``tol`` decades on a log axis.
        kwargs: For :meth:`~matplotlib.axes.Axes.plot`.
    """
    drawn: list[tuple[str, FloatArray, FloatArray]] = []
    repeats = 0
    for i, (name, x, y) in enumerate(series):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        shown = np.maximum(y, floor) if log else y
        same = next((other for other, ox, os in drawn if ox.shape == x.shape and os.shape == shown.shape
                     and shown.size and np.isfinite(os).any() and np.allclose(ox, x)
                     and _alike(os, shown, log=log, tol=tol)), None)
        style = dict(kwargs, color=kwargs.get("color", f"C{i % 10}"))
        label = name
        if same is not None:
            style.update(ls=_COINCIDENT[repeats % len(_COINCIDENT)], marker="o", markevery=max(1, x.size // 12),
                         markersize=4, markerfacecolor="none", lw=1.6)
            label = f"{label} (coincides with {same})"
            repeats += 1
        ax.plot(x, shown, label=label, **style)
        drawn.append((name, x, shown))
    if log:
        ax.set_yscale("log")
        bottom, top = ax.get_ylim()
        ax.set_ylim(max(bottom, floor / 2), top)
        ax.axhline(floor, color="0.7", lw=0.8, ls="-.", label=f"floor {floor:g}: round-off below")


def plot_result(result: Run, title: str | None = None, axes: Sequence[Axes] | None = None, *,
                pyplot: bool = False, shared: Mapping[str, tuple[float, float]] | None = None,
                note: str = "") -> Figure:
    """Draw q and q_d per joint, the error, and the torque, like the paper's Figs. 6-8.

    A task-space run (:func:`is_task_run`) is drawn by :func:`plot_task_result` instead: its tip and RCM
    errors, its torques against their limits and its posture errors, in :data:`TASK_PANELS` panels.

    Args:
        result: The run.
        title: The figure's title (default: the scenario's description or name); the controller's description
            follows it on a line of its own (:func:`result_title`).
        axes: ``n + 2`` axes to draw into (``n`` joints, the error, the torque), e.g. from
            ``plt.subplots(n + 2, 1, sharex=True)`` (a task-space run: :data:`TASK_PANELS`); default: a new
            figure.
        pyplot: Make the new figure through pyplot, so that ``fig.show()`` and ``plt.show()`` work from a
            script; otherwise it is a plain :class:`~matplotlib.figure.Figure` that only ``savefig`` needs
            (no global state: what lapgrasp's own outputs use).
        shared: y limits ``{"error": (lo, hi), "torque": (lo, hi)}`` shared with other figures (see
            :func:`shared_limits`), so that figures set side by side compare at a glance; ``note`` says with
            which, under the title.
        note: A line under the title (e.g. which figures share the limits); none when empty.

    Returns:
        The figure drawn into (the new one, or the one holding ``axes``).

    Raises:
        LapgraspError: ``axes`` of another count.
    """
    if is_task_run(result):
        return plot_task_result(cast("TaskRun", result), title, axes, pyplot=pyplot, shared=shared, note=note)
    n = len(result.joint_names)
    if axes is None:
        size = (9, 2.3 * (n + 2))
        if pyplot:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=size, layout="constrained")
        else:
            fig = Figure(figsize=size, layout="constrained")
        axes = fig.subplots(n + 2, 1, sharex=True)
    else:
        axes = list(np.ravel(np.asarray(axes, dtype=object)))
        if len(axes) != n + 2:
            raise LapgraspError(f"plot needs {n + 2} axes ({n} joints, the error, the torque), got {len(axes)}: "
                                f"plt.subplots({n + 2}, 1, sharex=True) makes them")
        fig = cast("Figure", axes[0].figure)  # a SubFigure's axes would give their SubFigure, same drawing API
    for j, name in enumerate(result.joint_names):
        ax = axes[j]
        ax.plot(result.t, result.q_ref[:, j], "k--", lw=1.2, label=r"$q_d$")
        ax.plot(result.t, result.q[:, j], lw=1.5, label="$q$")
        ax.set_ylabel(f"{name} [rad]")
        ax.legend(loc="upper right", fontsize=8)
    for j, name in enumerate(result.joint_names):
        axes[n].plot(result.t, result.error[:, j], label=name)
        axes[n + 1].plot(result.t, result.tau[:, j], label=name)
    axes[n].set_ylabel(r"$e = q_d - q$ [rad]")
    axes[n].axhline(0.0, color="0.6", lw=0.8)
    axes[n].legend(loc="upper right", fontsize=8)
    axes[n + 1].set_ylabel("u [N m]")
    axes[n + 1].legend(loc="upper right", fontsize=8)
    axes[n + 1].set_xlabel("t [s]")
    for key, ax in (("error", axes[n]), ("torque", axes[n + 1])):
        if shared and key in shared:
            ax.set_ylim(*shared[key])
    fig.suptitle(result_title(result, title, note), fontsize=11 if note else None)
    return fig



#: The panels of a task-space run's figure (:func:`plot_task_result`).
TASK_PANELS = 4


def _new_figure(size: tuple[float, float], *, pyplot: bool) -> Figure:
    """A constrained-layout figure, through pyplot or plain (see :func:`plot_result`)."""
    if pyplot:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=size, layout="constrained")
    return Figure(figsize=size, layout="constrained")


def plot_task_result(result: TaskRun, title: str | None = None, axes: Sequence[Axes] | None = None, *,
                     pyplot: bool = False, shared: Mapping[str, tuple[float, float]] | None = None,
                     note: str = "") -> Figure:
    """A task-space run in four panels: the tip error, the RCM error, the torques against their limits, the posture.

    The panels, top to bottom: the tip error ``x_d - x`` per world axis and its norm [mm]; the RCM error [mm];
    each joint's torque as a fraction of its limit, overlaid; each joint's posture error ``q_d - q`` [rad] against
    the posture reference the null space tracks, overlaid. 10 x 10.5 in: 1,100 x 1,155 px at lapgrasp's 110 dpi.

    Args:
        result: The run.
        title: The figure's title (default: the scenario's description or name, :func:`result_title`).
        axes: :data:`TASK_PANELS` axes to draw into, e.g. from ``plt.subplots(4, 1, sharex=True)``; default: a
            new figure.
        pyplot: Make the new figure through pyplot (see :func:`plot_result`).
        shared: y limits shared with other figures (:func:`shared_limits`): its ``"error"`` [rad] is the posture
            panel's; a torque in N m does not apply to fractions of the limits.
        note: A line under the title; none when empty.

    Returns:
        The figure drawn into.

    Raises:
        LapgraspError: ``axes`` of another count.
    """
    if axes is None:
        fig = _new_figure((10, 10.5), pyplot=pyplot)
        axes = list(fig.subplots(TASK_PANELS, 1, sharex=True))
    else:
        axes = list(np.ravel(np.asarray(axes, dtype=object)))
        if len(axes) != TASK_PANELS:
            raise LapgraspError(f"a task-space run's plot needs {TASK_PANELS} axes (tip error, RCM error, torque, "
                                f"posture error), got {len(axes)}: plt.subplots({TASK_PANELS}, 1, sharex=True) "
                                "makes them")
        fig = cast("Figure", axes[0].figure)
    t = result.t
    outside = {"loc": "center left", "bbox_to_anchor": (1.01, 0.5), "fontsize": 7}
    tip_ax, rcm_ax, tau_ax, posture_ax = axes

    e = 1e3 * (result.tip_ref - result.tip)  # [mm]
    norm = np.linalg.norm(e, axis=1)
    for k, axis in enumerate("xyz"):
        tip_ax.plot(t, e[:, k], lw=1.0, label=f"${axis}_d - {axis}$")
    tip_ax.plot(t, norm, "k", lw=1.2, label=r"$|x_d - x|$")
    tip_ax.axhline(0.0, color="0.6", lw=0.8)
    rms = float(np.sqrt(np.mean(norm**2))) if norm.size else float("nan")
    tip_ax.set_title(f"tip error: RMS {rms:.3g} mm, max {np.max(norm, initial=0.0):.3g} mm", fontsize=9)
    tip_ax.set_ylabel("tip error [mm]")
    tip_ax.legend(**outside)

    if result.rcm_error is not None:
        rcm = 1e3 * np.asarray(result.rcm_error, dtype=float)
        rcm_ax.plot(t, rcm, "C3", lw=1.2, label="distance trocar - instrument axis")
        rcm_ax.set_title(f"RCM error: RMS {float(np.sqrt(np.mean(rcm**2))):.3g} mm, "
                         f"max {np.max(rcm, initial=0.0):.3g} mm", fontsize=9)
        rcm_ax.legend(**outside)
    else:
        rcm_ax.set_title("RCM error: the run has no trocar", fontsize=9)
    rcm_ax.set_ylabel("RCM error [mm]")

    limit = result.torque_limit
    if limit is not None:
        usable = np.isfinite(limit) & (limit > 0)
        fraction = np.where(usable, result.tau / np.where(usable, limit, 1.0), np.nan)
        for j, name in enumerate(result.joint_names):
            tau_ax.plot(t, fraction[:, j], lw=1.0, color=f"C{j % 10}", ls="-" if j < 10 else "--", label=name)
        for level in (-1.0, 1.0):
            tau_ax.axhline(level, color="r", lw=0.8, ls=":")
        peak = np.nanmax(np.abs(fraction), axis=0, initial=0.0) if t.size else np.zeros(len(limit))
        j = int(np.argmax(peak))
        tau_ax.set_title(f"torque / limit: peak {peak[j]:.3g} at {result.joint_names[j]} "
                         f"({np.max(np.abs(result.tau[:, j]), initial=0.0):.3g} of {limit[j]:.3g} N m); "
                         "dotted: the limits", fontsize=9)
        tau_ax.set_ylabel(r"$u_j / u_{j,\max}$")
    else:
        for j, name in enumerate(result.joint_names):
            tau_ax.plot(t, result.tau[:, j], lw=1.0, color=f"C{j % 10}", ls="-" if j < 10 else "--", label=name)
        tau_ax.set_title("torque: the run has no effort limits", fontsize=9)
        tau_ax.set_ylabel("u [N m]")
    tau_ax.legend(**outside)

    for j, name in enumerate(result.joint_names):
        posture_ax.plot(t, result.error[:, j], lw=1.0, color=f"C{j % 10}", ls="-" if j < 10 else "--", label=name)
    posture_ax.axhline(0.0, color="0.6", lw=0.8)
    posture_ax.set_title("posture error against the posture reference (the null space's task, not the tip's)",
                         fontsize=9)
    posture_ax.set_ylabel(r"posture $q_d - q$ [rad]")
    posture_ax.set_xlabel("t [s]")
    posture_ax.legend(**outside)
    if shared and "error" in shared:
        posture_ax.set_ylim(*shared["error"])
    fig.suptitle(result_title(result, title, note), fontsize=11 if note else None)
    return fig


def result_title(result: Run, title: str | None = None, note: str = "") -> str:
    """The title :func:`plot_result` gives a run: ``title`` (or the scenario's description), then its controller.

    The controller is named as it describes itself (:meth:`~lapgrasp.controllers.Controller.describe`: its
    law's own name and gains), so a run's figure says which law ran whatever its scenario's description says.

    Args:
        result: The run.
        title: The first line (default: the scenario's description, else its name).
        note: A last line (e.g. which figures share the limits); none when empty.
    """
    heading = title or result.info.get("description") or result.info.get("scenario", "")
    controller = result.info.get("controller") or ""
    lines = [heading] if controller and controller in heading else [heading, controller]
    return "\n".join(line for line in [*lines, note] if line)


def shared_limits(results: Sequence[Run], margin: float = 0.05) -> dict[str, tuple[float, float]]:
    """The error and torque y limits that hold every run of ``results``, for :func:`plot_result`'s ``shared``.

    Args:
        results: The runs.
        margin: The fraction of each span added on each side.

    Returns:
        ``{"error": (lo, hi), "torque": (lo, hi)}`` [rad], [N m].
    """
    out = {}
    for key, attr in (("error", "error"), ("torque", "tau")):
        lo = min(float(np.min(getattr(r, attr))) for r in results)
        hi = max(float(np.max(getattr(r, attr))) for r in results)
        pad = margin * (hi - lo) or 1.0
        out[key] = (lo - pad, hi + pad)
    return out


def plot_inputs(results: Mapping[str, Run], title: str = "") -> Figure:
    """Control inputs of several runs, one panel each (the paper's Fig. 9).

    Args:
        results: The runs, by the label of their panel.
        title: The figure's title.

    Returns:
        A plain :class:`~matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(9, 3 * len(results)), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(results), 1, sharex=True, sharey=True))  # one torque scale
    for ax, (label, res) in zip(axes, results.items(), strict=True):
        for j, name in enumerate(res.joint_names):
            ax.plot(res.t, res.tau[:, j], label=f"$u$ {name}")
        ax.set_title(f"{label}: energy {res.control_energy():.4g} N$^2$m$^2$s, "
                     f"feedback energy {res.feedback_energy():.4g} N$^2$m$^2$s, peak {res.peak_torque():.3g} N m",
                     fontsize=9)
        ax.set_ylabel("u [N m]")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title} (one torque axis for all panels)" if len(results) > 1 else title)
    return fig


def plot_error_norms(results: Mapping[str, Run], title: str = "", band: float | None = None) -> Figure:
    """``max_j |e_j(t)|`` of several runs on a log scale.

    Args:
        results: The runs, by their legend label.
        title: The figure's title.
        band: A horizontal line at this error [rad] (e.g. a tolerance band); none when ``None``.

    Returns:
        A plain :class:`~matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    for label, res in results.items():
        ax.semilogy(res.t, np.maximum(res.error_norm(), 1e-16), label=label)
    if band is not None:
        ax.axhline(band, color="0.5", ls=":", label=f"band {band:g} rad")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\max_j |e_j|$ [rad]")
    ax.legend(fontsize=8)
    ax.grid(visible=True, which="both", alpha=0.3)
    fig.suptitle(title)
    return fig


def plot_noise_curve(levels: FloatArray, errors: FloatArray) -> Figure:
    """Identification's relative parameter error against the measurement noise level (log-log).

    The noise-free point (level 0) cannot sit on a log axis: it is drawn as a dashed line and named.

    Args:
        levels: Noise std over signal RMS, one per point (0 for the noise-free run).
        errors: ``||estimate - truth|| / ||truth||`` at each level.

    Returns:
        A plain :class:`~matplotlib.figure.Figure`.
    """
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    noisy = levels > 0
    ax.loglog(levels[noisy], np.maximum(errors[noisy], ERROR_FLOOR), "o-", label="with noise")
    if np.any(~noisy):
        clean = float(np.max(errors[~noisy]))
        ax.axhline(max(clean, ERROR_FLOOR), ls="--", color="0.4",
                   label=f"noise-free: {clean:.2e}" + (" (at the floor)" if clean < ERROR_FLOOR else ""))
    ax.set_xlabel("noise std / signal RMS (q, v, a, torque)")
    ax.set_ylabel("||estimate - truth|| / ||truth||")
    ax.set_title("identification under measurement noise")
    ax.grid(visible=True, which="both", alpha=0.3)
    drawn_legend(ax)
    return fig
