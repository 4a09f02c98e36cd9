"""The controllers side by side, beyond the paper: ``lapgrasp compare``.

The paper rejects a constant tremor torque with integral action on an exactly
known model without actuator limits. This module runs every controller of
lapgrasp under four conditions, on the Section 5 plant and on the realistic
grasper's wrist, and tabulates what each achieves:

- **constant tremor**: the paper's constant ``d`` while tracking a sinusoid;
  the residual error once settled and the time to stay within a band;
- **physiological tremor**: 8-12 Hz tremor torque (and, on the grasper, a
  tremor force at the jaw tip through ``J(q)^T``); the attenuation in the
  band, measured from the simulated error spectrum and predicted from the
  error transfer function, in dB relative to the plant without feedback;
- **saturation**: from rest, a step of the reference larger than the
  actuators can follow at once, under the constant tremor (the Section 5
  plant's actuators limited to 30 N m, gravity needing 8 N m; the grasper at
  its ProGrasp limits); the time at the limit, the overshoot and the settling
  time;
- **model error**: the controller's masses and inertias scaled by 0.5 to 1.5
  against the plant's; the residual tracking error.

Gains are matched so the comparison is fair: at a bandwidth ``p`` the PD
loop has a double pole at ``-p``, the integral laws a triple pole at ``-p``,
and the observer a double pole at ``-p`` with ``K_O = p`` (the same three
poles as the integral: on a constant-``M`` plant the same error transfer
function) or ``K_O = 10 p`` (disturbance rejection ten times faster than the
tracking loop). Every run saturates at the plant's effort limits; the
back-calculation row adds anti-windup to the torque-level integral, which
changes nothing while no joint saturates.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import atomic_write, atomic_write_text, strict_json
from ..analysis import ErrorDynamics, band_attenuation_db, delta_along, psd
from ..controllers import (
    ComputedTorque,
    ComputedTorqueIntegral,
    ComputedTorqueObserver,
    ComputedTorqueTorqueIntegral,
    Controller,
    Gains,
)
from ..disturbances import ConstantDisturbance, Disturbance, PhysiologicalTremor, StepDisturbance, ToolForce
from ..exceptions import CompareError
from ..model import Robot, load_robot
from ..plots import drawn_legend, plot_series
from ..references import Constant, Reference, Sinusoid
from ..results import SimulationResult
from ..simulation import simulate
from ..studies.executors import map_processes
from ..tremor import BAND, TremorSignal

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .._typing import FloatArray

#: The model scales of the model-error condition (controller's model / plant's).
MODEL_SCALES = (0.5, 0.75, 1.0, 1.25, 1.5)


@dataclass(frozen=True)
class ControllerKind:
    """One row of the comparison: how to build the controller at bandwidth ``p``.

    Attributes:
        label: The row's name in the table and the legends.
        build: ``build(robot, p)``, the controller on ``robot`` with its gains matched at ``p`` [1/s].
    """

    label: str
    build: Callable[[Robot, float], Controller]

    def error_dynamics(self, controller: Controller) -> ErrorDynamics:
        """The joint-0 error transfer function on the nominal model.

        Args:
            controller: A controller :attr:`build` made.
        """
        g = controller.gains
        return ErrorDynamics(float(g.kp[0]), float(g.kd[0]), float(g.ki[0]), float(controller.ko[0]))


def _pd(robot: Robot, p: float) -> Gains:
    return Gains.of(robot.nv, kp=p * p, kd=2 * p)


KINDS = (
    ControllerKind("PD (eq. 13)", lambda r, p: ComputedTorque(r, _pd(r, p), saturate=True)),
    ControllerKind("integral, acceleration level (eq. 7-8)",
                   lambda r, p: ComputedTorqueIntegral(r, Gains.triple_pole(r.nv, p), saturate=True)),
    ControllerKind("integral, torque level",
                   lambda r, p: ComputedTorqueTorqueIntegral(r, Gains.triple_pole(r.nv, p), saturate=True)),
    ControllerKind("integral, torque level + back-calculation",
                   lambda r, p: ComputedTorqueTorqueIntegral(r, Gains.triple_pole(r.nv, p), saturate=True,
                                                             anti_windup="back-calculation", tracking_time=1 / p)),
    ControllerKind("momentum observer, K_O = p",
                   lambda r, p: ComputedTorqueObserver(r, _pd(r, p), saturate=True, observer_gain=p)),
    ControllerKind("momentum observer, K_O = 10 p",
                   lambda r, p: ComputedTorqueObserver(r, _pd(r, p), saturate=True, observer_gain=10 * p)),
)


@dataclass
class Plant:
    """One plant of the comparison and its conditions.

    Attributes:
        key, title: Short name (file names) and description.
        robot: The plant.
        pole: The bandwidth ``p`` [1/s] the gains are matched at.
        reference: The tracked reference of the tremor and model-error runs.
        constant: The constant tremor.
        tremor: The 8-12 Hz tremor torque.
        tool_tremor: The tremor force at the tool, or ``None``.
        step: The reference [rad] of the saturation run, which starts at rest at zero: the first
            joint steps, the others hold.
        step_robot: The plant of the saturation run (its effort limits may be lower).
        dt: Plant step [s].
        duration: Length [s] of the constant-disturbance and model-error runs.
        tremor_duration: Length [s] of the tremor and tool-tremor runs.
        step_duration: Length [s] of the saturation run.
        settle: Residuals are measured over ``t >= settle`` [s] (a whole period of the reference).
        band: Band [rad] of the rejection and settling times.
    """

    key: str
    title: str
    robot: Robot
    pole: float
    reference: Reference
    constant: Disturbance
    tremor: Disturbance
    tool_tremor: Disturbance | None
    step: FloatArray
    step_robot: Robot
    dt: float
    duration: float
    tremor_duration: float
    step_duration: float
    settle: float
    band: float


def plants(*, short: bool = False) -> list[Plant]:
    """The Section 5 plant and the realistic grasper's wrist, with their conditions.

    Args:
        short: Cut the tremor runs to a few seconds, so the spectra average less (tests and notebooks);
            the other runs are as long either way.
    """
    s5 = load_robot("section5_two_link")
    wrist = load_robot("lapgrasp", joints=["wrist_pitch", "wrist_yaw"])
    return [
        # p = 5 1/s: kp = 75, kd = 15, ki = 125 for the integral laws, on M ~ 2.5 kg m^2
        Plant("section5", "Section 5 plant (unit two-link arm, M of order 1 kg m^2)", s5, pole=5.0,
              reference=Sinusoid(amplitude=0.5, omega=1.0, phase=[0.0, math.pi / 2]),
              constant=ConstantDisturbance([1.0, 0.5]),
              tremor=PhysiologicalTremor(TremorSignal(amplitude=[1.0, 0.5], slow=[0.2, 0.1], seed=11)),
              tool_tremor=None, step=np.array([1.0, 0.0]), step_robot=s5.with_effort_limit(30.0), dt=1e-3,
              duration=15.0, tremor_duration=6.0 if short else 12.0, step_duration=8.0,
              settle=15.0 - 2 * math.pi, band=1e-3),
        # p = 100 1/s as the shipped grasper scenarios; tremor 0.01-0.02 N m, or about 1 N at the tip
        Plant("grasper", "8 mm grasper wrist (pitch, yaw; M ~ 3e-5 kg m^2, ProGrasp effort limits)", wrist,
              pole=100.0, reference=Sinusoid(amplitude=[0.3, 0.2], omega=math.pi, phase=[0.0, math.pi / 2]),
              constant=StepDisturbance([0.02, 0.02], t0=0.5),
              tremor=PhysiologicalTremor(TremorSignal(amplitude=[0.02, 0.015], slow=[0.004, 0.003], seed=11)),
              tool_tremor=ToolForce(TremorSignal(amplitude=[1.0, 1.0, 0.5], slow=[0.2, 0.2, 0.1], seed=12)),
              step=np.array([1.2, 0.0]), step_robot=wrist, dt=5e-4, duration=3.0,
              tremor_duration=4.0 if short else 8.0, step_duration=1.5, settle=1.0, band=1e-4),
    ]


@dataclass
class Comparison:
    """The comparison's numbers and runs.

    Attributes:
        rows: One dict of metrics per (plant, controller).
        runs: ``runs[plant][condition][controller label]``: the curves of the figures (error norm
            over time, error spectra, the saturated step's ``q`` and ``u`` of the first joint,
            residual per model scale).
        plants: The plants compared.
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    runs: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    plants: list[Plant] = field(default_factory=list)

    def table(self) -> str:
        """The Markdown table: one row per plant and controller."""
        cols = [
            ("plant", "plant", "{}"),
            ("controller", "controller", "{}"),
            ("constant_residual", "constant tremor: residual [rad]", "{:.2e}"),
            ("constant_rejection_time", "constant tremor: time into band [s]", "{:.3g}"),
            ("tremor_db", "8-12 Hz tremor: measured [dB]", "{:+.1f}"),
            ("tremor_db_predicted", "8-12 Hz tremor: predicted [dB]", "{:+.1f}"),
            ("tool_db", "tool-force tremor: measured [dB]", "{:+.1f}"),
            ("tool_db_predicted", "tool-force tremor: predicted [dB]", "{:+.1f}"),
            ("saturated", "saturated step: time at limit [s]", "{:.3g}"),
            ("saturation_overshoot", "saturated step: overshoot [rad]", "{:.3g}"),
            ("saturation_settling", "saturated step: time into band [s]", "{:.3g}"),
            ("saturation_swing", "saturated step: held joint's swing [rad]", "{:.3g}"),
            ("model_error_low", f"model x{MODEL_SCALES[0]:g}: residual [rad]", "{:.2e}"),
            ("model_error_high", f"model x{MODEL_SCALES[-1]:g}: residual [rad]", "{:.2e}"),
            ("model_error_worst", "worst over model x0.5-1.5 [rad]", "{:.2e}"),
        ]
        return markdown_table(self.rows, cols)

    def report(self) -> str:
        """The Markdown report: conditions, the table and how to read it."""
        lines = ["# Controllers compared: tremor, saturation, model error", ""]
        for p in self.plants:
            lines.append(f"- **{p.key}**: {p.title}; gains matched at p = {p.pole:g} 1/s; "
                         f"dt = {p.dt:g} s, runs of {p.duration:g} s (tremor {p.tremor_duration:g} s); "
                         f"residuals over t >= {p.settle:.3g} s; band {p.band:g} rad; saturated step "
                         f"to {np.round(p.step, 3).tolist()} rad at effort limits "
                         f"{np.round(p.step_robot.effort_limit, 3).tolist()} N m.")
        lines += [
            "",
            "Residuals are max |e| over a whole period of the reference once settled. Attenuation is "
            "relative to the plant without feedback (e'' = -M^-1 d): 0 dB lets the tremor through, "
            "negative dB removes it. The "
            "prediction weights the error transfer function of the nominal loop by the simulated tremor's "
            "own spectrum; 'time into band' is inf when a run never stays within the band.",
            "",
            self.table(),
            "",
            "Figures: `<plant>-constant.png`, `<plant>-tremor.png`, `<plant>-saturation.png`, "
            "`<plant>-model-error.png`. Numbers: `compare.json`.",
            "",
        ]
        return "\n".join(lines)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``compare.md``, ``compare.json`` and the figures into ``out_dir``.

        Args:
            out_dir: The folder written into.

        Returns:
            The paths written.
        """
        figures = {f"{p.key}-{name}": fig for p in self.plants for name, fig in _figures(self, p).items()}
        return write_outputs(out_dir, figures, "compare", self.rows, self.report())


def markdown_table(rows: list[dict[str, Any]], cols: list[tuple[str, str, str]]) -> str:
    """A Markdown table of ``rows``; a missing value is ``n/a``.

    Args:
        rows: One dict per table row.
        cols: ``(key, title, format)`` per column: the row's key, the header, a :meth:`str.format` string.
    """
    lines = ["| " + " | ".join(title for _, title, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join("n/a" if r.get(k) is None else f.format(r[k]) for k, _, f in cols) + " |")
    return "\n".join(lines)


def write_outputs(out_dir: str | Path, figures: dict[str, Figure], stem: str, rows: list[dict[str, Any]],
                  report: str) -> list[Path]:
    """Write ``<name>.png`` per figure, ``<stem>.json`` (the rows, strict JSON) and ``<stem>.md`` (the report).

    Args:
        out_dir: The folder written into (made if missing).
        figures: The figures by file name, without ``.png``.
        stem: The name of the JSON and Markdown files.
        rows: The rows of numbers (``inf`` and ``nan`` are written as ``null``).
        report: The Markdown report.

    Returns:
        The paths written: the figures, then the JSON, then the Markdown.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figures.items():
        path = out / f"{name}.png"
        atomic_write(path, partial(fig.savefig, dpi=100))
        written.append(path)
    atomic_write_text(out / f"{stem}.json", strict_json(rows, indent=1) + "\n")  # inf as null
    atomic_write_text(out / f"{stem}.md", report)
    return written + [out / f"{stem}.json", out / f"{stem}.md"]


def _attenuation(ed: ErrorDynamics, res: SimulationResult, delta: FloatArray) -> tuple[float, float]:
    """Joint-averaged band attenuation [dB] of a run whose ``delta = M^-1 d`` is given, measured and predicted."""
    skip = res.t >= 0.5  # leave the start-up transient out of the spectra
    measured = [band_attenuation_db(res.error[skip, j], delta[skip, j], res.dt, BAND) for j in range(delta.shape[1])]
    predicted = [ed.predicted_band_attenuation_db(delta[skip, j], res.dt, BAND) for j in range(delta.shape[1])]
    return float(np.mean(measured)), float(np.mean(predicted))


def _overshoot(res: SimulationResult, step: FloatArray) -> float:
    """Largest excursion of the stepped joint (the first) past its target [rad]."""
    return float(max(0.0, np.max((res.q[:, 0] - res.q_ref[:, 0]) * np.sign(step[0]))))


@lru_cache(maxsize=2)
def _plants_by_key(*, short: bool) -> dict[str, Plant]:
    """The plants, built once per process (worker processes build their own)."""
    return {p.key: p for p in plants(short=short)}


def _run_one(plant_key: str, kind_index: int, *, short: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every condition for one controller on one plant: its table row and the curves of its figures."""
    plant, kind = _plants_by_key(short=short)[plant_key], KINDS[kind_index]
    # on the reference from t = 0: the comparison is of disturbance rejection, not of a start-up transient
    robot, p = plant.robot, plant.pole
    common: dict[str, Any] = {"dt": plant.dt, "start": "reference"}
    controller = kind.build(robot, p)
    row: dict[str, Any] = {"plant": plant.key, "controller": kind.label, "describe": controller.describe()}
    curves: dict[str, Any] = {}

    res = simulate(robot, controller, plant.reference, plant.constant, duration=plant.duration, **common)
    curves["constant"] = (res.t, res.error_norm())
    row["constant_residual"] = res.error_after(plant.settle)
    row["constant_rejection_time"] = res.rejection_time(plant.band)

    ed = kind.error_dynamics(controller)
    res = simulate(robot, controller, plant.reference, plant.tremor, duration=plant.tremor_duration, **common)
    delta = delta_along(robot, res.q, res.disturbance)
    row["tremor_db"], row["tremor_db_predicted"] = _attenuation(ed, res, delta)
    row["tremor_rms"] = float(np.sqrt(np.mean(res.error[res.t >= 0.5] ** 2)))
    skip = res.t >= 0.5
    f, s_ee = psd(res.error[skip, 0], res.dt)
    _, s_dd = psd(delta[skip, 0], res.dt)
    keep = (f > 0.5) & (f < 40)
    curves["tremor"] = (f[keep], s_ee[keep], np.abs(ed.frequency_response(f[keep])) ** 2 * s_dd[keep],
                        s_dd[keep] / (2 * np.pi * f[keep]) ** 4)
    row["tool_db"] = row["tool_db_predicted"] = None
    if plant.tool_tremor is not None:
        res = simulate(robot, controller, plant.reference, plant.tool_tremor, duration=plant.tremor_duration,
                       **common)
        row["tool_db"], row["tool_db_predicted"] = _attenuation(ed, res, delta_along(robot, res.q, res.disturbance))

    sat = plant.step_robot
    res = simulate(sat, kind.build(sat, p), Constant(plant.step), plant.constant, duration=plant.step_duration,
                   q0=np.zeros(sat.nv), v0=np.zeros(sat.nv), **common)
    curves["saturation"] = (res.t, res.q[:, 0], res.tau[:, 0])
    row["saturated"] = res.saturated_fraction() * res.duration
    row["saturation_overshoot"] = _overshoot(res, plant.step)
    row["saturation_settling"] = res.rejection_time(plant.band)
    row["saturation_swing"] = float(np.abs(res.error[:, 1:]).max()) if sat.nv > 1 else None

    residuals = {}
    for scale in (MODEL_SCALES[0], 1.0, MODEL_SCALES[-1]) if short else MODEL_SCALES:
        if scale == 1.0:
            residuals[scale] = row["constant_residual"]
            continue
        res = simulate(robot, kind.build(robot.scaled(scale), p), plant.reference, plant.constant,
                       duration=plant.duration, **common)
        residuals[scale] = res.error_after(plant.settle)
    curves["model"] = residuals
    row["model_error"] = {f"{s:g}": v for s, v in residuals.items()}
    row["model_error_low"], row["model_error_high"] = residuals[MODEL_SCALES[0]], residuals[MODEL_SCALES[-1]]
    row["model_error_worst"] = max(residuals.values())
    return row, curves


def run_comparison(*, short: bool = False, plant_keys: tuple[str, ...] | None = None,
                   progress: Callable[[str], None] | None = None, workers: int | None = None) -> Comparison:
    """Run every controller under every condition on each plant.

    Args:
        short: Shorter tremor runs (see :func:`plants`) and model scales 0.5, 1 and 1.5 only.
        plant_keys: Only these plants (``"section5"``, ``"grasper"``); default both.
        progress: Called with a line per plant and controller as it finishes.
        workers: Worker processes, one (plant, controller) pair each at a time; ``None`` or 1: this
            process. The numbers are the same either way.

    Raises:
        CompareError: an unknown plant key or a bad ``workers``, before anything runs.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise CompareError(f"workers must be an integer >= 1, got {workers!r}")
    selected = list(_plants_by_key(short=short).values())
    known = [p.key for p in selected]
    if plant_keys is not None:
        unknown = sorted(set(plant_keys) - set(known))
        if unknown:
            raise CompareError(f"unknown plant {', '.join(map(repr, unknown))}; choose from {', '.join(known)}")
        selected = [p for p in selected if p.key in plant_keys]
    tasks = [(p.key, i) for p in selected for i in range(len(KINDS))]
    say = progress or (lambda line: None)
    done: dict[tuple[str, int], tuple[dict[str, Any], dict[str, Any]]] = {}
    if workers is None or workers == 1:
        for task in tasks:
            done[task] = _run_one(*task, short=short)
            say(f"{task[0]}: {KINDS[task[1]].label}")
    else:
        def collect(task: tuple[Any, ...], result: tuple[dict[str, Any], dict[str, Any]]) -> None:
            done[task[0], task[1]] = result
            say(f"{task[0]}: {KINDS[task[1]].label}")

        map_processes(functools.partial(_run_one, short=short), tasks, workers, collect)  # the studies' executor
    comparison = Comparison(plants=selected)
    for key, index in tasks:  # rows in table order, whatever order the workers finished in
        row, curves = done[key, index]
        comparison.rows.append(row)
        for condition, curve in curves.items():
            comparison.runs.setdefault(key, {}).setdefault(condition, {})[KINDS[index].label] = curve
    return comparison


def _figures(comparison: Comparison, plant: Plant) -> dict[str, Figure]:
    from matplotlib.figure import Figure

    runs = comparison.runs[plant.key]

    def panel(title: str, xlabel: str, ylabel: str, draw: Callable[[Axes], None]) -> Figure:
        fig = Figure(figsize=(9, 4.5), layout="constrained")
        ax = fig.subplots()
        draw(ax)
        ax.set(xlabel=xlabel, ylabel=ylabel)
        ax.grid(visible=True, which="both", alpha=0.3)
        drawn_legend(ax, fontsize=7)
        fig.suptitle(f"{plant.key}: {title}")
        return fig

    def constant(ax: Axes) -> None:
        plot_series(ax, [(label, t, norm) for label, (t, norm) in runs["constant"].items()], log=True)
        ax.axhline(plant.band, color="0.5", ls=":", label=f"band {plant.band:g} rad")

    def tremor(ax: Axes) -> None:
        for i, (label, (f, s_ee, s_predicted, _)) in enumerate(runs["tremor"].items()):
            ax.semilogy(f, s_ee, color=f"C{i}", label=label)
            ax.semilogy(f, s_predicted, color=f"C{i}", ls="--", lw=0.8)
        f, _, _, s_open = next(iter(runs["tremor"].values()))  # the same tremor in every run
        ax.semilogy(f, s_open, color="k", lw=1.2, label="no feedback")
        ax.axvspan(*BAND, color="0.9", zorder=0)

    def model_error(ax: Axes) -> None:
        plot_series(ax, [(label, list(res), list(res.values())) for label, res in runs["model"].items()], log=True,
                    marker=".")

    joint = plant.robot.joint_names[0]
    figs = {
        "constant": panel("constant tremor", "t [s]", r"$\max_j |e_j|$ [rad]", constant),
        "tremor": panel("8-12 Hz tremor, simulated (solid) and predicted (dashed)", "frequency [Hz]",
                        f"PSD of $e$ ({joint}) [rad$^2$/Hz]", tremor),
        "model-error": panel("model error, constant tremor while tracking",
                             "controller's model / plant (masses and inertias)", "residual max |e| [rad]",
                             model_error),
    }

    fig = Figure(figsize=(9, 6), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    plot_series(ax1, [(label, t, q0) for label, (t, q0, _) in runs["saturation"].items()])
    plot_series(ax2, [(label, t, tau0) for label, (t, _, tau0) in runs["saturation"].items()])
    ax1.axhline(plant.step[0], color="k", ls="--", lw=0.8)
    ax1.set_ylabel(f"{joint} [rad]")
    ax2.set(xlabel="t [s]", ylabel="u [N m]")
    drawn_legend(ax1, fontsize=7)
    fig.suptitle(f"{plant.key}: a step beyond the effort limits "
                 f"({np.round(plant.step_robot.effort_limit, 3).tolist()} N m)")
    figs["saturation"] = fig
    return figs
