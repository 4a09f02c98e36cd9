"""Joint space against task space through a trocar: ``lapgrasp compare --plant panda-trocar``.

The grasper on the Panda follows the planned suturing path of the shipped
``panda-trocar-suture`` scenario, the shaft through the trocar, under three
conditions:

- **tremor force**: the scenario's 8-12 Hz hand-tremor force at the tip (at most 1 N);
- **constant force**: a constant 1 N lateral force at the tip (the paper's constant tremor, in task space);
- **teleoperation tremor**: no force, but the surgeon's hand tremor (0.15 mm per axis) on the path itself.

Three controllers, matched so the comparison is fair:

- **joint-space baseline**: computed torque with the torque-level integral, every joint's triple pole at
  ``-p`` (``p`` the tip's), tracking the path resolved into joint space (:func:`lapgrasp.trocar.joint_path`:
  the task law's own closed-loop inverse kinematics), so it asks for the same tip path and the same RCM;
- **task-space PD** and **task-space PD+I**: the scenario's resolved-acceleration law, without and with
  the tip's integral (the RCM keeps its own PD+I in both).

Columns: the tip's RMS and largest error [mm] (from the first second on: the error after the start),
the largest RCM error [mm] over the whole run, the attenuation in the 8-12 Hz band [dB] measured and
predicted, and the peak torque as a fraction of its joint's limit. For a force the attenuation is the
tip error's band power against the free plant's response to ``delta = J M^-1 J^T F`` (the task-space
disturbance acceleration), as :mod:`lapgrasp.experiments.compare` measures joint space; its prediction is the
tip's error transfer function ``E/Delta`` (for the baseline too: with the same poles on every joint,
``J e_q`` obeys it). For the teleoperation tremor it is the tremor the tip follows, against the
tremor on the path, predicted 0 dB: the law feeds the reference's acceleration forward, so the error obeys
the free error equation and the tip follows the path, tremor included, whatever the gains (the
tremor must be filtered out of the surgeon's command, not rejected by the loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from ..analysis import ErrorDynamics, band_attenuation_db, psd
from ..controllers import ComputedTorqueTorqueIntegral, Controller, Gains, TaskSpaceComputedTorque
from ..disturbances import ToolForce
from ..exceptions import CompareError
from ..plan import TaskPath, tip_tremor
from ..plots import drawn_legend, plot_series
from ..scenarios import load_scenario
from ..simulation import simulate
from ..tremor import BAND
from ..trocar import joint_path, rcm_error
from .compare import markdown_table, write_outputs

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable
    from pathlib import Path

    from matplotlib.figure import Figure

    from .._typing import FloatArray
    from ..model import Robot
    from ..references import Reference

#: One controller's curves: time [s], the tip's error norm [m], the RCM error [m].
Curve: TypeAlias = "tuple[FloatArray, FloatArray, FloatArray]"

SCENARIO = "panda-trocar-suture"
#: The constant force of the constant-force condition [N], lateral to the entry direction.
CONSTANT_FORCE = (0.6, -0.8, 0.0)
#: The teleoperation tremor's amplitude per axis [m] (:data:`lapgrasp.plan.TIP_TREMOR_AMPLITUDE`).
TELEOP_AMPLITUDE = 1.5e-4
CONDITIONS = ("tremor force", "constant force", "teleoperation tremor")
CONTROLLERS = ("joint-space baseline", "task-space PD", "task-space PD+I")


@dataclass
class TrocarComparison:
    """Rows of metrics and the curves of the figure.

    Attributes:
        rows: One row of metrics per condition and controller (the table's and ``trocar.json``'s).
        curves: ``curves[condition][controller]``, the figure's curves.
        settings: The run's settings the report states (timing, gains, the trocar).
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    curves: dict[str, dict[str, Curve]] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    def table(self) -> str:
        """The Markdown table: one row per condition and controller."""
        cols = [("condition", "condition", "{}"), ("controller", "controller", "{}"),
                ("tip_rms_mm", "tip RMS [mm]", "{:.3g}"), ("tip_max_mm", "tip max [mm]", "{:.3g}"),
                ("rcm_max_mm", "RCM max [mm]", "{:.3g}"), ("band_db", "8-12 Hz measured [dB]", "{:+.1f}"),
                ("band_db_predicted", "8-12 Hz predicted [dB]", "{:+.1f}"),
                ("peak_torque_fraction", "peak torque / limit", "{:.3g}"), ("peak_joint", "at joint", "{}")]
        return markdown_table(self.rows, cols)

    def report(self) -> str:
        """The Markdown report: the scenario, the gains, how to read the table, the table."""
        s = self.settings
        lines = ["# Through a trocar: the joint-space baseline against task-space PD and PD+I", "",
                 f"Scenario `{SCENARIO}`: the Panda with the grasper, the suturing path ({s['path_duration']:.3g} s, "
                 f"tip speed at most {s['v_max'] * 1e3:.3g} mm/s), the trocar at {s['trocar']} m; "
                 f"{s['duration']:g} s at dt = {s['dt']:g} s, control sampled at {s['control_rate']:g} Hz, "
                 "saturating at the effort limits. Tip gains: triple pole at "
                 f"-{s['pole']:g} 1/s (kp {s['kp']:g}, kd {s['kd']:g}, ki {s['ki']:g}); the RCM's PD+I "
                 f"{s['rcm_gains']}; the baseline's joints each at the tip's triple pole.", "",
                 "Tip errors from t = 1 s on; RCM over the whole run. Attenuation: for a force, the tip "
                 "error's 8-12 Hz power against the free plant's response to delta = J M^-1 J^T F (0 dB lets "
                 "the tremor through); for the teleoperation tremor, the tremor the tip follows against the "
                 "tremor on the path (0 dB: all of it).", "", self.table(), "",
                 "Figures: `panda-trocar.png`. Numbers: `trocar.json`.", ""]
        return "\n".join(lines)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``trocar.md``, ``trocar.json`` and ``panda-trocar.png`` into ``out_dir``.

        Args:
            out_dir: The folder written into.

        Returns:
            The paths written.
        """
        return write_outputs(out_dir, {"panda-trocar": _figure(self)}, "trocar", self.rows, self.report())


def task_delta(robot: Robot, q: FloatArray, force: FloatArray, frame: str = "tip") -> FloatArray:
    """``delta = J M^-1 J^T F`` [m/s^2] along a run, ``(T, 3)``.

    It is the tip acceleration a force ``F`` [N] at ``frame`` gives the plant, the input of the tip's error
    dynamics.

    Args:
        robot: The plant.
        q: Its configurations along the run, ``(T, nq)``.
        force: The force ``F`` [N] at each sample, in the world frame, ``(T, 3)``.
        frame: The frame the force acts at (and whose acceleration ``delta`` is).
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id(frame)
    out = np.empty((len(q), 3))
    for k, (qk, fk) in enumerate(zip(np.asarray(q, float), np.asarray(force, float), strict=True)):
        J = pin.computeFrameJacobian(model, data, qk, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        out[k] = J @ np.linalg.solve(robot.mass_matrix(qk), J.T @ fk)
    return out


def _band_db(e: FloatArray, x: FloatArray, dt: float) -> float:
    f, see = psd(e, dt)
    _, sxx = psd(x, dt)
    inside = (f >= BAND[0]) & (f <= BAND[1])
    return float(10 * np.log10(np.sum(see[inside]) / np.sum(sxx[inside])))


def run_trocar_comparison(*, short: bool = False, progress: Callable[[str], object] | None = None,
                          conditions: tuple[str, ...] = CONDITIONS) -> TrocarComparison:
    """Every controller under every condition (or those of :data:`CONDITIONS` named).

    Args:
        short: The first 2.5 s of the path only.
        progress: Called with a line per run done (e.g. ``print``); none when ``None``.
        conditions: The conditions to run, a part of :data:`CONDITIONS`.

    Raises:
        CompareError: An unknown condition, before anything runs.
    """
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        raise CompareError(f"unknown condition {unknown[0]!r}; choose from {', '.join(CONDITIONS)}")
    sc = load_scenario(SCENARIO)
    robot, task_pid, posture, tremor_force, kw = sc.build()
    if (not isinstance(task_pid, TaskSpaceComputedTorque) or task_pid.rcm is None
            or not isinstance(task_pid.path, TaskPath) or not isinstance(tremor_force, ToolForce)):
        raise CompareError(f"scenario {SCENARIO!r} must have a task-space law on a planned path with a trocar, "
                           "and a tool force")
    kw = dict(kw)
    kw.pop("backend", None)
    if short:
        kw["duration"] = 2.5
    dt, duration = kw["dt"], kw["duration"]
    g = task_pid.task_gains
    pole = float(g.kd[0] / 3)
    common: dict[str, Any] = dict(rcm=task_pid.rcm, rcm_gains=task_pid.rcm_gains, posture_kp=task_pid.gains.kp,
                  posture_kd=task_pid.gains.kd, damping=task_pid.damping, saturate=True)
    teleop_path = task_pid.path.with_tremor(tip_tremor(TELEOP_AMPLITUDE, seed=7))
    resolved = {"nominal": joint_path(task_pid, kw["q0"], duration, dt)}
    if "teleoperation tremor" in conditions:
        teleop_pid = TaskSpaceComputedTorque(robot, teleop_path, g.kp, g.kd, g.ki, **common)
        # the tremor starts 0.3 mm off the path and moving: a looser bound on the resolution's transient
        resolved["teleoperation"] = joint_path(teleop_pid, kw["q0"], duration, dt, tolerance=1e-3)
    joint_gains = Gains.triple_pole(robot.nv, pole)
    out = TrocarComparison(settings={
        "path_duration": task_pid.path.duration, "v_max": task_pid.path.v_max, "trocar": task_pid.rcm.tolist(),
        "duration": duration, "dt": dt, "control_rate": 1.0 / kw["control_dt"], "pole": pole,
        "kp": float(g.kp[0]), "kd": float(g.kd[0]), "ki": float(g.ki[0]), "rcm_gains": task_pid.rcm_gains.tolist()})
    for condition in conditions:
        teleop = condition == "teleoperation tremor"
        path = teleop_path if teleop else task_pid.path
        disturbance: ToolForce = (tremor_force if condition == "tremor force" else
                       ToolForce(list(CONSTANT_FORCE), "tip") if condition == "constant force" else
                       ToolForce([0.0, 0.0, 0.0], "tip"))
        laws: dict[str, tuple[Controller, Reference, ErrorDynamics]] = {
            "joint-space baseline": (ComputedTorqueTorqueIntegral(robot, joint_gains, saturate=True),
                                     resolved["teleoperation" if teleop else "nominal"],
                                     ErrorDynamics(float(g.kp[0]), float(g.kd[0]), float(g.ki[0]))),
            "task-space PD": (TaskSpaceComputedTorque(robot, path, g.kp, g.kd, 0.0, **common), posture,
                              ErrorDynamics(float(g.kp[0]), float(g.kd[0]))),
            "task-space PD+I": (TaskSpaceComputedTorque(robot, path, g.kp, g.kd, g.ki, **common), posture,
                                ErrorDynamics(float(g.kp[0]), float(g.kd[0]), float(g.ki[0]))),
        }
        out.curves[condition] = {}
        for label, (controller, reference, ed) in laws.items():
            res = simulate(robot, controller, reference, disturbance, **kw)
            nominal = task_pid.path(res.t)[0]
            if label == "joint-space baseline":  # a joint-space law knows no trocar: measure it
                res = res.with_changes(rcm_error=rcm_error(robot, res.q, task_pid.rcm))
            rcm = res.rcm_error
            if rcm is None:  # a task-space law with a trocar records it
                raise CompareError(f"{label} recorded no RCM error")
            e = (nominal if teleop else path(res.t)[0]) - res.tip  # teleoperation: against the intended path
            norm = np.linalg.norm(e, axis=1)
            late = res.t >= 1.0  # after the start
            measured: float | None
            predicted: float | None
            if teleop:
                x = teleop_path(res.t)[0] - nominal  # the tremor on the path
                measured = float(np.mean([_band_db((res.tip - nominal)[late, i], x[late, i], dt) for i in range(3)]))
                predicted = 0.0  # the tremor's acceleration is fed forward: e obeys the free error equation
            elif condition == "tremor force":
                delta = task_delta(robot, res.q, disturbance.forces(res.t))
                measured = float(np.mean([band_attenuation_db(e[late, i], delta[late, i], dt, BAND)
                                          for i in range(3)]))
                predicted = float(np.mean([ed.predicted_band_attenuation_db(delta[late, i], dt, BAND)
                                           for i in range(3)]))
            else:
                measured = predicted = None
            fraction = np.abs(res.tau).max(axis=0) / robot.effort_limit
            j = int(np.argmax(fraction))
            row = {"condition": condition, "controller": label,
                   "tip_rms_mm": float(np.sqrt(np.mean(norm[late] ** 2)) * 1e3),
                   "tip_max_mm": float(norm[late].max() * 1e3), "rcm_max_mm": float(rcm.max() * 1e3),
                   "band_db": measured, "band_db_predicted": predicted,
                   "peak_torque_fraction": float(fraction[j]), "peak_joint": robot.joint_names[j]}
            out.rows.append(row)
            out.curves[condition][label] = (res.t, norm, rcm)
            if progress:
                progress(f"{condition}, {label}: tip max {row['tip_max_mm']:.3g} mm, RCM max "
                         f"{row['rcm_max_mm']:.3g} mm")
    return out


def _figure(comparison: TrocarComparison) -> Figure:
    from matplotlib.figure import Figure

    conditions = list(comparison.curves)
    fig = Figure(figsize=(12, 3.4 * len(conditions)), layout="constrained")
    axes = fig.subplots(len(conditions), 2, squeeze=False)
    for i, condition in enumerate(conditions):
        ax_t, ax_r = axes[i]
        curves = comparison.curves[condition]
        plot_series(ax_t, [(label, t, tip * 1e3) for label, (t, tip, _) in curves.items()], log=True, floor=1e-6,
                    lw=0.8)
        plot_series(ax_r, [(label, t, rcm * 1e3) for label, (t, _, rcm) in curves.items()], log=True, floor=1e-6,
                    lw=0.8)
        ax_t.set(xlabel="t [s]", ylabel="|x_d - x| [mm]", title=f"{condition}: tip error")
        ax_r.set(xlabel="t [s]", ylabel="RCM error [mm]", title=f"{condition}: distance of the trocar to the shaft")
        ax_r.axhline(0.1, color="k", ls=":", lw=0.8, label="0.1 mm")
        for ax in (ax_t, ax_r):
            ax.grid(visible=True, which="both", alpha=0.3)
            drawn_legend(ax, fontsize=7)
    s = comparison.settings
    fig.suptitle(f"{SCENARIO}: joint space against task space (tip triple pole -{s['pole']:g} 1/s, "
                 f"{s['control_rate']:g} Hz control, dt {s['dt']:g} s)")
    return fig
