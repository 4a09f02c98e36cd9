"""A grasped payload, controller by controller: ``lapgrasp compare --payload``.

On the Section 5 plant and on the grasper's wrist, the plant grasps a point
mass at its ``tip`` frame at ``t0`` (0.5 and 2 times the last link's mass)
while tracking an exciting Fourier trajectory (the shipped ``section5-excite``
and ``grasper-excite`` references). The controllers' models never learn of
it, except the adaptive law's, which adapts its base parameters. Compared:

- PD, computed torque (eq. 13);
- the torque-level integral;
- the momentum observer (``K_O = 10 p``);
- adaptive computed torque (Slotine-Li, ``Lambda = p``, ``K_D = p M_avg``,
  Gamma whitened along the reference at the largest rate whose average holds,
  ``AVERAGING_LIMIT / period``: 0.1 1/s on both 10 s references).

Gains are matched at the plant's bandwidth ``p`` as in :mod:`lapgrasp.experiments.compare`.
The table gives the tracking error before ``t0`` (the last second), just after
it (the largest over ``t0 .. t0 + 20 / p``) and at steady state (the run's last
10 s on the Section 5 plant, 2 s on the wrist), the adaptive law's parameter
error at ``t0`` and at the end, and the torque against the effort limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from ..controllers import (
    AdaptiveComputedTorque,
    ComputedTorque,
    ComputedTorqueObserver,
    ComputedTorqueTorqueIntegral,
    Controller,
    Gains,
)
from ..model import Robot
from ..parameters import BaseParameters, Payload, physical_parameters
from ..plots import drawn_legend, plot_series
from ..references import Reference
from ..scenarios import load_scenario
from ..simulation import simulate
from .compare import markdown_table, write_outputs

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable
    from pathlib import Path

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .._typing import FloatArray

#: One controller's curves: time [s], ``max_j |e_j|`` [rad], the relative parameter error (adaptive law only).
Curve: TypeAlias = "tuple[FloatArray, FloatArray, FloatArray | None]"

#: The adaptive law's estimate against the plant: time [s], ``theta_hat`` ``(T, p)``, the plant's base parameters
#: before the grasp ``(p,)`` and after it ``(p,)``, and the base parameters' names.
Estimate: TypeAlias = "tuple[FloatArray, FloatArray, FloatArray, FloatArray, tuple[str, ...]]"

#: Payload masses, as multiples of the mass of the last link's body.
MASS_FACTORS = (0.5, 2.0)


@dataclass(frozen=True)
class PayloadPlant:
    """A plant of the comparison: its robot, bandwidth, reference and timing.

    Attributes:
        key: The plant's name in the table and the figure's file name.
        title: What the plant is, for the report.
        robot: The plant (the controllers' model is its URDF's, without payload).
        pole: The bandwidth ``p`` [1/s] the gains are matched at.
        reference: The exciting trajectory tracked.
        dt: The integration step [s].
        t0: When the payload is grasped [s].
        duration: The run's length [s].
        steady: The run's last seconds the steady error is taken over [s].
        control_dt: The controller's period [s] (default: every step).
        adapt_rate: The adaptive law's whitened rate [1/s] (default ``AVERAGING_LIMIT`` / the reference's
            period, the largest that holds without an ``AdaptationRateWarning``).
    """

    key: str
    title: str
    robot: Robot
    pole: float
    reference: Reference
    dt: float
    t0: float
    duration: float
    steady: float
    control_dt: float | None = None
    #: The adaptive law's whitened rate [1/s] (default AVERAGING_LIMIT / the reference's period).
    adapt_rate: float | None = None

    @property
    def last_link_mass(self) -> float:
        """Mass [kg] of the body the last joint carries (what the payload is scaled by)."""
        return float(self.robot.model.inertias[self.robot.model.njoints - 1].mass)


def payload_plants(*, short: bool = False) -> list[PayloadPlant]:
    """The two plants, on the shipped exciting trajectories.

    Args:
        short: Shorter runs (about half the adapting time), for tests and notebooks.
    """
    s5 = load_scenario("section5-excite").build()
    wrist = load_scenario("grasper-excite").build()
    # both adapt at 0.1 1/s (x the references' 10 s period = AVERAGING_LIMIT): on Section 5 the estimate
    # needs about 120 s after the grasp to converge (0.5 kg; at 2 kg, with K_D = p M_avg, much longer)
    return [
        PayloadPlant("section5", "Section 5 plant, tip payload", s5[0], 5.0, s5[2], 1e-3, 10.0,
                     70.0 if short else 130.0, steady=10.0),
        PayloadPlant("grasper", "8 mm grasper wrist, payload at the jaw tip", wrist[0], 100.0, wrist[2], 5e-4,
                     2.0, 12.0 if short else 30.0, steady=2.0, control_dt=1e-3),
    ]


def controllers(plant: PayloadPlant) -> dict[str, Controller]:
    """The four laws at the plant's bandwidth, on the URDF's model (no payload).

    Args:
        plant: The plant.

    Returns:
        The controllers by their label in the table.
    """
    r, p = plant.robot, plant.pole
    m_avg = float(np.mean(np.diag(r.mass_matrix(r.neutral()))))
    kd_adaptive = p * m_avg
    base = BaseParameters.of(r.model)
    period = float(getattr(plant.reference, "period", 10.0))  # the span whitened_gain averages over
    rate = plant.adapt_rate if plant.adapt_rate is not None else AdaptiveComputedTorque.AVERAGING_LIMIT / period
    gamma = AdaptiveComputedTorque.whitened_gain(r, plant.reference, rate, kd_adaptive, base=base)
    return {
        "PD (eq. 13)": ComputedTorque(r, Gains.of(r.nv, kp=p * p, kd=2 * p)),
        "integral, torque level": ComputedTorqueTorqueIntegral(r, Gains.triple_pole(r.nv, p)),
        "momentum observer, K_O = 10 p": ComputedTorqueObserver(r, Gains.of(r.nv, kp=p * p, kd=2 * p),
                                                                observer_gain=10 * p),
        "adaptive (Slotine-Li)": AdaptiveComputedTorque(r, lam=p, kd=kd_adaptive, gamma=gamma, base=base),
    }


@dataclass
class PayloadComparison:
    """Rows of metrics and the curves of the figures, per plant and payload.

    Attributes:
        rows: One row of metrics per plant, payload and controller (the table's and ``payload.json``'s).
        curves: ``curves[plant][payload mass [kg]][controller]``, the figures' curves.
        plants: The plants run.
        estimates: ``estimates[plant][payload mass [kg]]``, the adaptive law's ``theta_hat`` against the plant's
            base parameters before and after the grasp (:data:`Estimate`), the figures' right column.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    curves: dict[str, dict[float, dict[str, Curve]]] = field(default_factory=dict)
    plants: list[PayloadPlant] = field(default_factory=list)
    estimates: dict[str, dict[float, Estimate]] = field(default_factory=dict)

    def table(self) -> str:
        """The Markdown table: one row per plant, payload and controller."""
        cols = [("plant", "plant", "{}"), ("payload", "payload [kg]", "{:.4g}"), ("controller", "controller", "{}"),
                ("before", "max error before t0 [rad]", "{:.2e}"), ("after", "max error after t0 [rad]", "{:.2e}"),
                ("steady", "steady max error [rad]", "{:.2e}"),
                ("param_t0", "parameter error at t0", "{:.3g}"), ("param_end", "parameter error at end", "{:.2e}"),
                ("peak_torque", "peak torque [N m]", "{:.3g}"), ("effort_limit", "effort limit [N m]", "{:.3g}")]
        return markdown_table(self.rows, cols)

    def report(self) -> str:
        """The Markdown report: the plants, how to read the table, the table."""
        lines = ["# A grasped payload: PD, integral, observer and adaptive computed torque", ""]
        for p in self.plants:
            lines.append(f"- **{p.key}**: {p.title}; bandwidth p = {p.pole:g} 1/s; dt = {p.dt:g} s"
                         + (f", control at {1 / p.control_dt:g} Hz" if p.control_dt else "")
                         + f"; the payload (a point mass at `tip`, "
                         f"{' and '.join(f'{f:g}' for f in MASS_FACTORS)} x the last link's "
                         f"{p.last_link_mass:.4g} kg) is grasped at t0 = {p.t0:g} s; runs of {p.duration:g} s.")
        lines += ["", "Before t0: the last second before it. After t0: the largest error over t0 .. t0 + "
                  "20 / p. Steady: the run's last seconds (10 s on section5, 2 s on the grasper). Parameter error: "
                  "||theta_b - theta_b,true|| / ||theta_b,true|| of the adaptive law's estimate against the base "
                  "parameters of the plant with its payload (n/a for the laws that do not estimate them).", "",
                  self.table(), "", "Figures: `payload-<plant>.png`. Numbers: `payload.json`.", ""]
        return "\n".join(lines)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``payload.md``, ``payload.json`` and ``payload-<plant>.png`` into ``out_dir``.

        Args:
            out_dir: The folder written into.

        Returns:
            The paths written.
        """
        figures = {f"payload-{p.key}": _figure(self, p) for p in self.plants}
        return write_outputs(out_dir, figures, "payload", self.rows, self.report())


def run_payload_comparison(*, short: bool = False, plant_keys: tuple[str, ...] | None = None,
                           progress: Callable[[str], object] | None = None) -> PayloadComparison:
    """Every controller on every plant under each payload.

    Args:
        short: Shorter runs (see :func:`payload_plants`).
        plant_keys: The plants to run, by key (default: both).
        progress: Called with a line per run done (e.g. ``print``); none when ``None``.
    """
    out = PayloadComparison()
    for plant in payload_plants(short=short):
        if plant_keys and plant.key not in plant_keys:
            continue
        out.plants.append(plant)
        out.curves[plant.key] = {}
        out.estimates[plant.key] = {}
        after = 20.0 / plant.pole
        for factor in MASS_FACTORS:
            payload = Payload(factor * plant.last_link_mass, frame="tip", t0=plant.t0)
            curves: dict[str, Curve] = {}
            for label, controller in controllers(plant).items():
                q0, v0, _ = plant.reference(0.0)
                res = simulate(plant.robot, controller, plant.reference, duration=plant.duration, dt=plant.dt,
                               control_dt=plant.control_dt, q0=q0, v0=v0, payload=payload)
                e = np.abs(res.error).max(axis=1)
                t = res.t
                row = {"plant": plant.key, "payload": payload.mass, "controller": label,
                       "before": float(e[(t >= plant.t0 - 1.0) & (t < plant.t0)].max()),
                       "after": float(e[(t >= plant.t0) & (t <= plant.t0 + after)].max()),
                       "steady": float(e[t >= plant.duration - plant.steady].max()),
                       "param_t0": None, "param_end": None,
                       "peak_torque": float(np.abs(res.tau).max()),
                       "effort_limit": float(np.min(plant.robot.effort_limit))}
                param = None
                if isinstance(controller, AdaptiveComputedTorque):
                    truth = controller.base.base(physical_parameters(plant.robot.model,
                                                                     payload.theta_with(plant.robot.model)))
                    est = controller.estimate(res.z)
                    before = controller.base.base(physical_parameters(plant.robot.model))
                    out.estimates[plant.key][payload.mass] = (t, est, before, truth, controller.base.names)
                    param = np.linalg.norm(est - truth, axis=1) / np.linalg.norm(truth)
                    row["param_t0"] = float(param[np.searchsorted(t, plant.t0)])
                    row["param_end"] = float(param[-1])
                out.rows.append(row)
                curves[label] = (t, e, param)
                if progress:
                    progress(f"{plant.key}, payload {payload.mass:.4g} kg, {label}: after t0 {row['after']:.2e} "
                             f"rad, steady {row['steady']:.2e} rad")
            out.curves[plant.key][payload.mass] = curves
    return out


def _figure(comparison: PayloadComparison, plant: PayloadPlant) -> Figure:
    from matplotlib.figure import Figure

    masses = list(comparison.curves[plant.key])
    estimates = comparison.estimates.get(plant.key, {})
    fig = Figure(figsize=(16.5 if estimates else 11, 3.6 * len(masses)), layout="constrained")
    axes = fig.subplots(len(masses), 3 if estimates else 2, squeeze=False)
    for i, mass in enumerate(masses):
        curves = comparison.curves[plant.key][mass]
        ax_e, ax_p = axes[i][:2]
        if mass in estimates:
            plot_estimates(axes[i][2], *estimates[mass], t0=plant.t0)
            axes[i][2].set_title(f"payload {mass:.4g} kg: adaptive estimate vs the plant", fontsize=9)
        plot_series(ax_e, [(label, t, e) for label, (t, e, _) in curves.items()], log=True)
        ax_e.axvline(plant.t0, color="k", ls=":", lw=0.8, label=f"grasp at t0 = {plant.t0:g} s")
        ax_e.set(xlabel="t [s]", ylabel=r"$\max_j |e_j|$ [rad]", title=f"payload {mass:.4g} kg: tracking error")
        ax_e.title.set_fontsize(9)  # three columns: the titles stay within their axes
        drawn_legend(ax_e, fontsize=7)
        for label, (t, _, param) in curves.items():
            if param is not None:
                ax_p.semilogy(t, np.maximum(param, 1e-12), label=label)
        ax_p.axvline(plant.t0, color="k", ls=":", lw=0.8, label="grasp")
        ax_p.set(xlabel="t [s]", ylabel="||theta_b - truth|| / ||truth||",
                 title=f"payload {mass:.4g} kg: adaptive law's parameter error")
        ax_p.title.set_fontsize(9)
        ax_p.grid(visible=True, which="both", alpha=0.3)
        ax_e.grid(visible=True, which="both", alpha=0.3)
        drawn_legend(ax_p, fontsize=7)
    fig.suptitle(f"{plant.key}: {plant.title}")
    return fig


def plot_estimates(ax: Axes, t: FloatArray, estimate: FloatArray, before: FloatArray, after: FloatArray,
                   names: tuple[str, ...] = (), *, t0: float) -> None:
    """The adaptive law's estimate ``theta_hat(t)`` against the plant's base parameters, before and after a grasp.

    Each base parameter has a colour: its estimate is solid, the plant's value is dotted up to the grasp and
    dashed after it; the grasp is a vertical line, named in the legend.

    Args:
        ax: The axes.
        t: Times [s], ``(T,)``.
        estimate: The estimate ``theta_hat``, ``(T, p)`` (SI units of each base parameter).
        before: The plant's base parameters before the grasp (its URDF's), ``(p,)``.
        after: The plant's base parameters with its payload, ``(p,)``.
        names: The base parameters' names (default ``theta_1 .. theta_p``).
        t0: The grasp's time [s].
    """
    from matplotlib import colormaps

    t = np.asarray(t, dtype=float)
    end = float(t[-1]) if t.size else t0
    count = np.shape(estimate)[1]
    for k in range(count):
        color = f"C{k}" if count <= 10 else colormaps["tab20"](k % 20)  # a colour each
        name = names[k] if k < len(names) else f"theta_{k + 1}"
        ax.plot(t, estimate[:, k], color=color, lw=1.3, label=f"estimate {name}")
        ax.hlines(before[k], min(float(t[0]), t0) if t.size else t0, t0, colors=color, linestyles=":", lw=1.6)
        ax.hlines(after[k], t0, end, colors=color, linestyles="--", lw=1.2)
    ax.plot([], [], "k:", lw=1.6, label="plant before the grasp")  # the styles' entries, once each
    ax.plot([], [], "k--", lw=1.2, label="plant after the grasp (with the payload)")
    ax.axvline(t0, color="k", ls="-.", lw=0.9, label=f"grasp at t0 = {t0:g} s")
    ax.set(xlabel="t [s]", ylabel="base parameter (SI)")
    ax.grid(visible=True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles, labels, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
