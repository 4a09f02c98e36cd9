"""Reports of a gain study: heatmaps, the Pareto front, and the best gains.

:func:`write_report` reads a study's Parquet table and writes

- ``heatmaps.png``: rejection time and control energy over (k_p, k_i), one
  column per k_d, with the Routh-Hurwitz boundary k_d k_p = k_i drawn;
- ``pareto.png``: feedback energy against rejection time, the non-dominated points marked (the feedback
  energy, ``int |u - u_ff|^2 dt``, is what the gains cost: the total control energy is dominated by the
  gravity compensation every gain set pays alike);
- ``disturbance.png``: error after settling against disturbance magnitude at several gains (or, in a study
  that holds the disturbance, against the first of model error, effort scale and amplitude that it varies);
- ``report.md``: the study's runs (duration, step, band and hold: the energies are integrals over the run, so
  they compare only with runs of its length), then the best gains found beside the paper's Fig. 7 and Fig. 8
  gains, run on the same base scenario, with rejection time, feedback energy and total energy side by side.

A study of a task-space base (``trocar-gains``) is judged by the tip's error after settling [m] where a
joint-space one is by its rejection time: the heatmaps are over the tip's (k_p, k_i), the Pareto front is
feedback energy against that error, and the best gains are the shipped scenario's beside the best found (the
paper's joint gains mean nothing for the arm's tip).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from .._io import atomic_write_text, first_line, read_parquet, require
from ..controllers import TaskSpaceComputedTorque
from ..exceptions import LapgraspError, LimitExceeded, StudyError
from ..plots import drawn_legend
from ..results import DEFAULT_HOLD, rejection_header, rejection_note, rejection_text
from ..scenarios import load_scenario
from ..studies import (
    MAX_POINTS,
    Study,
    from_mapping,
    law_columns,
    parts_dir,
    run_rows,
)

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Mapping

    import pandas as pd
    from matplotlib.axes import Axes

    from .._typing import BoolArray, FloatArray
    from ..controllers.base import Controller

PAPER_GAINS = {"paper Fig. 7": (2.4, 4.2, 1.0), "paper Fig. 8": (12.0, 21.0, 5.0)}


def read_results(path: str | Path) -> tuple[Study, pd.DataFrame]:
    """``(study, table)`` of a results file written by :func:`lapgrasp.studies.run_study`.

    Args:
        path: The study's Parquet table.

    Raises:
        StudyError: no such file, an unfinished sweep, or a file that is not a study table; one line.
        LimitExceeded: a table over ``max_cells`` (said by its footer, before anything is read).
    """
    require("pyarrow", "studies", "a study report")
    path = Path(path)
    if not path.is_file():
        parts = parts_dir(path)
        if not path.exists() and parts.is_dir():
            raise StudyError(f"{path} is unfinished: its finished chunks are in {parts}; rerun the same "
                             f"`lapgrasp sweep STUDY --out {path}` to finish it")
        raise StudyError(f"{path}: no such results file; run `lapgrasp sweep STUDY --out {path}` first")
    try:
        table = read_parquet(path)  # sized from its footer first (lapgrasp.limits: max_cells)
    except LimitExceeded:
        raise
    except Exception as e:  # noqa: BLE001 - pyarrow raises many types on a file that is not Parquet
        raise StudyError(f"{path}: not a lapgrasp study table: not a readable Parquet file ({first_line(e)})") from e
    meta = table.schema.metadata or {}
    try:
        spec = json.loads(meta[b"lapgrasp_study"])
    except KeyError:
        raise StudyError(f"{path}: not a lapgrasp study table (no study in its metadata); "
                         "give a table written by `lapgrasp sweep`") from None
    except ValueError as e:
        raise StudyError(f"{path}: not a lapgrasp study table (its study metadata is not JSON: {e})") from e
    if not isinstance(spec, dict):
        raise StudyError(f"{path}: not a lapgrasp study table (its study metadata is not a table of keys)")
    name = meta.get(b"lapgrasp_study_name", str(spec.get("name", "study")).encode()).decode(errors="replace")
    study = from_mapping(spec, name, max_points=max(MAX_POINTS, table.num_rows))
    missing = [c for c in (*study.points.columns, *REQUIRED) if c not in table.schema.names]
    if missing:
        raise StudyError(f"{path}: not a lapgrasp study table of {study.name!r}: it lacks the columns "
                         f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}")
    return study, table.to_pandas()


#: The robustness figure's x axes, in order of preference: the first the study varies is drawn.
ROBUSTNESS = {"disturbance_scale": "disturbance magnitude (x the base)",
              "model_scale": "model error: the controller's inertial parameters (x the plant's)",
              "effort_scale": "effort limits (x the base)", "amplitude_scale": "reference amplitude (x the base)"}

REQUIRED = ("rms_error", "max_error", "error_after_settling", "rejection_time", "control_energy", "feedback_energy",
            "peak_torque", "stable", "diverged", "status", "reason")


def _nominal(df: pd.DataFrame, *, ok_only: bool = True) -> pd.DataFrame:
    """The points that succeeded (``ok_only``; else every point) at the nominal conditions.

    Nominal: the nominal disturbance, amplitude and model (or the nearest present).
    """
    ok = df[df["status"] == "ok"] if ok_only else df
    mask = np.ones(len(ok), bool)
    for key in ("disturbance_scale", "amplitude_scale", "model_scale"):
        values = ok[key].to_numpy()
        if values.size:
            mask &= values == values[np.argmin(np.abs(values - 1.0))]
    return ok[mask]


def _counts(df: pd.DataFrame) -> str:
    return (f"{len(df)} points ({int((df['status'] == 'ok').sum())} ok, {int((df['status'] == 'diverged').sum())} "
            f"diverged, {int((df['status'] == 'failed').sum())} failed)")


def _nothing_succeeded(study: Study, df: pd.DataFrame, out: Path) -> list[Path]:
    """The report of a study no point of which succeeded: what happened, and no figures of nothing."""
    lines = [f"# Study {study.name}: {_counts(df)}", "",
             f"No point succeeded, so there are no heatmaps, Pareto front or best gains to show. Base scenario: "
             f"{study.base.name}; rejection band {study.band:g} rad.", ""]
    reasons = df["reason"].fillna("").astype(str).str.replace(r"[0-9.e+-]+ s$", "N s", regex=True)
    common = reasons[reasons != ""].value_counts().head(5)
    if len(common):
        lines += ["| status | reason | points |", "|---|---|---|"]
        for reason, n in common.items():
            status = df.loc[reasons == reason, "status"].iloc[0]
            lines.append(f"| {status} | {reason.replace('|', '/')} | {n} |")
        lines.append("")
    lines.append("Lower the gains or the disturbance, or shorten the step of the base scenario, and sweep again.")
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    return [out / "report.md"]


def pareto_front(energy: FloatArray, time: FloatArray) -> BoolArray:
    """Mask of the points no other point beats in both energy and rejection time.

    Args:
        energy: The points' energy [N²m²s] (the report's front: their feedback energy).
        time: Their rejection time [s] (or, in a task-space study, the tip's error after settling [m]).
    """
    finite = np.isfinite(energy) & np.isfinite(time)
    idx = np.flatnonzero(finite)
    order = idx[np.lexsort((energy[idx], time[idx]))]
    mask = np.zeros(energy.size, bool)
    best = np.inf
    for i in order:
        if energy[i] < best:
            mask[i], best = True, energy[i]
    return mask


def _run_nominal(study: Study, gains: dict[str, dict[str, float]]) -> list[dict[str, Any]]:
    """Rows of ``gains`` (by label: the gain columns each sets) run on the study's base, nominal parameters.

    They run at the nominal disturbance, amplitude, model, effort limits and payload, as the study runs a point;
    each row carries its ``label``.
    """
    import pandas as pd

    nominal = dict(study.points.iloc[0].to_dict(), disturbance_scale=1.0, amplitude_scale=1.0, model_scale=1.0,
                   effort_scale=1.0, point=-1)
    if "payload_mass" in nominal:
        nominal["payload_mass"] = study.base.build().settings["payload"].mass
    out = run_rows(study, pd.DataFrame([nominal | g for g in gains.values()]), threads=2)
    keys = _gain_keys(study.base.build().controller)
    for row, label in zip(out, gains, strict=True):
        row["label"] = label
        row.update(_report_gains(pd.DataFrame([row]), keys).iloc[0].to_dict())
    return out


def _gain_keys(controller: Controller) -> dict[str, tuple[str, ...]]:
    """The law's columns the report's ``k_p``, ``k_d`` and ``k_i`` are, one per joint (or tip axis).

    The adaptive law's ``k_p`` is its ``Lambda``; a law without integral action has no ``k_i`` columns (empty).
    """
    columns = law_columns(controller)
    kp = "kp" if "kp" in columns else "lambda"
    return {gain: tuple(columns.get(key, ())) for gain, key in (("kp", kp), ("kd", "kd"), ("ki", "ki"))}


def _report_gains(df: pd.DataFrame, keys: Mapping[str, tuple[str, ...]]) -> pd.DataFrame:
    """``df`` with the report's gain columns ``kp_<entry>``, ``kd_<entry>``, ``ki_<entry>`` (``k_i = 0`` if none)."""
    entries = [c.removeprefix("kp_").removeprefix("lambda_") for c in keys["kp"]]
    added = {}
    for gain, columns in keys.items():
        for entry, column in zip(entries, columns or [None] * len(entries), strict=True):
            if f"{gain}_{entry}" not in df.columns or column not in (None, f"{gain}_{entry}"):
                added[f"{gain}_{entry}"] = df[column] if column is not None else 0.0
    return df.assign(**added) if added else df


def paper_points(study: Study) -> list[dict[str, Any]]:
    """The paper's Fig. 7 and Fig. 8 gains run on the study's base scenario, nominal parameters.

    Args:
        study: The study (its base scenario and how it runs a point).

    Returns:
        One result row per gain set, with its ``label``.
    """
    keys = _gain_keys(study.base.build().controller)  # the law's columns of each gain (PD: no k_i)
    return _run_nominal(study, {label: {column: x for g, x in zip(("kp", "kd", "ki"), gains, strict=True)
                                        for column in keys[g]}
                                for label, gains in PAPER_GAINS.items()})


def base_point(study: Study) -> list[dict[str, Any]]:
    """A task-space base scenario's own tip and RCM gains, nominal parameters, as the study runs them.

    Args:
        study: A study of a task-space base scenario.

    Returns:
        One result row, with its ``label``.

    Raises:
        StudyError: The base scenario's law is not task-space.
    """
    controller = study.base.build().controller
    if not isinstance(controller, TaskSpaceComputedTorque):
        raise StudyError(f"{study.base.name}: a base point needs a task-space law, not {type(controller).__name__}")
    columns = law_columns(controller)  # kp_x, ..., rcm_gains_kp, ...: the base's own values of each
    g = controller.task_gains
    gains = {column: float(value)
             for key, values in (("kp", g.kp), ("kd", g.kd), ("ki", g.ki), ("rcm_gains", controller.rcm_gains))
             for column, value in zip(columns[key], values, strict=True)}
    return _run_nominal(study, {f"{study.base.name} (base)": gains})


def write_report(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the report of the study table ``results`` into ``out_dir``.

    Args:
        results: The study's Parquet table, as :func:`lapgrasp.studies.run_study` writes it.
        out_dir: The folder written into (made if missing).

    Returns:
        The paths written: the three figures and ``report.md``; ``report.md`` alone when no point succeeded.

    Raises:
        StudyError: ``results`` is no finished study table (see :func:`read_results`).
    """
    study, df = read_results(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    task = study.task_space
    keys = _gain_keys(study.base.build().controller)
    df = _report_gains(df, keys)  # k_p, k_d, k_i per joint (or tip axis): the law's, k_i = 0 without
    j0 = keys["kp"][0].removeprefix("kp_").removeprefix("lambda_")
    # what a gain set is judged by: the rejection time (joint space) or the tip's settled error (task space)
    primary, primary_label = (("tip_error_after_settling", "tip error after settling [m]") if task else
                              ("rejection_time", f"rejection time to {study.band:g} rad, held the last "
                                                 f"{100 * DEFAULT_HOLD:g} % [s]"))
    if not (df["status"] == "ok").any():
        return _nothing_succeeded(study, df, out)
    nominal = _nominal(df)
    nominal_all = _nominal(df, ok_only=False)  # the diverged and failed too, for the heatmaps' marks
    written = []

    fig = _heatmaps(study, nominal, nominal_all, j0, primary, primary_label, task=task)
    fig.savefig(out / "heatmaps.png", dpi=100)
    written.append(out / "heatmaps.png")

    front = pareto_front(nominal["feedback_energy"].to_numpy(), nominal[primary].to_numpy())
    paper = base_point(study) if task else paper_points(study)
    fig = _pareto(study, nominal, front, paper, primary, primary_label, task=task)
    fig.savefig(out / "pareto.png", dpi=100)
    written.append(out / "pareto.png")

    _robustness(df, j0, task=task).savefig(out / "disturbance.png", dpi=100)
    written.append(out / "disturbance.png")

    lines = _best_gains(study, df, nominal, paper, j0, primary, task=task)
    lines[4:4] = [study_runs(study, rejection=not task), ""]  # after the heading and the base scenario's line
    lines += ["", f"Pareto front: {int(front.sum())} of {len(nominal)} nominal points.", ""]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    written.append(out / "report.md")
    return written


def _heatmaps(study: Study, nominal: pd.DataFrame, nominal_all: pd.DataFrame, j0: str, primary: str,
              primary_label: str, *, task: bool) -> Figure:
    """Heatmaps of ``primary`` and the control energy over (k_p, k_i), one column per k_d."""
    kds = sorted(nominal[f"kd_{j0}"].unique())
    fig = Figure(figsize=(5 * len(kds), 8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(2, len(kds), squeeze=False))
    for col, kd in enumerate(kds):
        sub = nominal[nominal[f"kd_{j0}"] == kd]
        kps, kis = np.sort(sub[f"kp_{j0}"].unique()), np.sort(sub[f"ki_{j0}"].unique())
        for row, (metric, label) in enumerate(((primary, primary_label.replace(f" to {study.band:g} rad", "")),
                                               ("control_energy", "energy [N²m²s]"))):
            grid = sub.pivot_table(index=f"ki_{j0}", columns=f"kp_{j0}", values=metric, aggfunc="mean")
            grid = grid.reindex(index=kis, columns=kps)
            values = grid.to_numpy(dtype=float)
            unstable, diverged = _cell_flags(nominal_all[nominal_all[f"kd_{j0}"] == kd], j0, kps, kis)
            shown = np.where(np.isfinite(values) & ~unstable & ~diverged, values, np.nan)
            ax = axes[row, col]
            K_P, K_I = np.meshgrid(kps, kis)
            for mask, marker, what in ((unstable, "x", "Routh-Hurwitz unstable (not in the colour scale)"),
                                       (diverged & ~unstable, "+", "diverged (not in the colour scale)")):
                if mask.any():
                    ax.scatter(K_P[mask], K_I[mask], marker=marker, c="k", s=40, zorder=3, label=what)
            positive = shown[np.isfinite(shown) & (shown > 0)]
            norm = LogNorm(positive.min(), positive.max()) if positive.size and positive.min() > 0 else None
            mesh = ax.pcolormesh(kps, kis, shown, shading="nearest", norm=norm, cmap="viridis")
            if np.isfinite(shown).any():  # a colour bar of no cell would be a scale of nothing
                fig.colorbar(mesh, ax=ax, label=label)
            ax.set_xscale("log")
            _k_i_axis(ax, kis)
            _routh_hurwitz_boundary(ax, kd, kps)
            ax.set_xlabel("tip k_p [1/s²]" if task else "k_p [1/s²]")
            ax.set_ylabel("tip k_i [1/s³]" if task else "k_i [1/s³]")
            title = f"{label.split(' [')[0]}, k_d = {kd:g}"
            if metric == "rejection_time":  # said in the title: a note inside the axes would hide cells
                title += f"\nwhite: not settled within {study.band:g} rad (held the last {100 * DEFAULT_HOLD:g} %)"
            ax.set_title(title, fontsize=10)
            drawn_legend(ax, loc="lower right", fontsize=7)
    return fig


def _cell_flags(every: pd.DataFrame, j0: str, kps: FloatArray, kis: FloatArray) -> tuple[BoolArray, BoolArray]:
    """The (k_i, k_p) cells of one k_d that are Routh-Hurwitz unstable, and those that diverged.

    Those cells are not in the colour scale: they are marked, not coloured.
    """
    unstable, diverged = (every.assign(flag=flag.astype(float)).pivot_table(
        index=f"ki_{j0}", columns=f"kp_{j0}", values="flag", aggfunc="max")
        .reindex(index=kis, columns=kps).fillna(0.0).to_numpy(dtype=float) > 0
        for flag in ((every["status"] != "failed") & ~every["stable"].astype(bool),
                     every["status"] == "diverged"))
    return unstable, diverged


def _k_i_axis(ax: Axes, kis: FloatArray) -> None:
    """The k_i axis: logarithmic, or linear through zero and logarithmic beyond when k_i = 0 is among ``kis``."""
    if kis.min() > 0:
        ax.set_yscale("log")
        ax.set_ylim(kis.min() / 1.2, kis.max() * 1.2)
    else:  # k_i = 0 (PD) among the points: linear through zero, logarithmic beyond the least k_i > 0
        lin = float(kis[kis > 0].min()) if (kis > 0).any() else 1.0
        ax.set_yscale("symlog", linthresh=lin)
        ax.set_ylim(-0.5 * lin, max(kis.max(), lin) * 1.2)


def _routh_hurwitz_boundary(ax: Axes, kd: float, kps: FloatArray) -> None:
    """The boundary ``k_i = k_d k_p``, drawn where it is in view and said where it is not."""
    kp_line = np.geomspace(kps.min(), kps.max(), 50)
    low, high = ax.get_ylim()
    inside = (kd * kp_line <= high) & (kd * kp_line >= low)
    if inside.any():  # drawn where it is in view, and said where it is not
        ax.plot(kp_line[inside], kd * kp_line[inside], "r--", lw=1.5, label="Routh-Hurwitz: k_d k_p = k_i")
    else:
        where = "above the view: every cell stable" if kd * kps.min() > high else \
            "below the view: every cell with k_i > 0 unstable"
        # top right: the legend is at the bottom right, the corners' notes go in the title
        ax.text(0.98, 0.98, f"Routh-Hurwitz boundary k_d k_p = k_i {where}", transform=ax.transAxes,
                ha="right", va="top", fontsize=7, bbox={"fc": "white", "alpha": 0.7, "lw": 0})


def _pareto(study: Study, nominal: pd.DataFrame, front: BoolArray, paper: list[dict[str, Any]], primary: str,
            primary_label: str, *, task: bool) -> Figure:
    """Feedback energy against ``primary``: the points, the Pareto ``front``, and the ``paper`` (or base) gains."""
    energy, rtime = nominal["feedback_energy"].to_numpy(), nominal[primary].to_numpy()
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    finite = np.isfinite(rtime) & np.isfinite(energy)
    ax.scatter(rtime[finite], energy[finite], s=10, c="0.6", label="points")
    order = np.argsort(rtime[front])
    ax.plot(rtime[front][order], energy[front][order], "o-", c="C3", label="Pareto front")
    for row in paper:
        ax.scatter([row[primary]], [row["feedback_energy"]], marker="*", s=150, label=row["label"])
    never = int((~finite).sum()) + sum(1 for row in paper if not np.isfinite(row[primary]))
    if never:  # an inf is said, not dropped silently
        _note_above(ax, f"not drawn: {never} point(s) not settled within {study.band:g} rad (rejection time inf)")
    if task:
        ax.set_xscale("log")
    ax.set_xlabel(primary_label)
    ax.set_ylabel("feedback energy [N²m²s]: int |u - u_ff|² dt")
    drawn_legend(ax, fontsize=8)
    return fig


def _note_above(ax: Axes, text: str) -> None:
    """A note just above the axes, left-aligned: out of the data, the legend and any corner text's way.

    A legend's ``loc="best"`` does not avoid texts, so a note inside the axes may end up under it.
    """
    ax.text(0.0, 1.01, text, transform=ax.transAxes, ha="left", va="bottom", fontsize=8)


def _robustness(df: pd.DataFrame, j0: str, *, task: bool) -> Figure:
    """The settled error against the first parameter of :data:`ROBUSTNESS` the study varies, at several gains.

    The disturbance magnitude (or, in a study that holds it, the first of the model error, effort scale or
    amplitude that it varies) is on the x axis, the other parameters nominal.
    """
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    keys = [f"kp_{j0}", f"kd_{j0}", f"ki_{j0}"]
    varied = [k for k in ROBUSTNESS if df[k].nunique() > 1]
    x_key = varied[0] if varied else next(iter(ROBUSTNESS))
    held = np.ones(len(df), bool)
    for key in ROBUSTNESS:
        if key != x_key:
            values = df[key].to_numpy()
            held &= values == values[np.argmin(np.abs(values - 1.0))]
    # Routh-Hurwitz-unstable gain sets are not lines of a rejection plot: they are said, not drawn
    ok = df[(df["status"] == "ok") & held & df["stable"]]
    ran = df["status"].isin(["ok", "diverged"])  # a failed point is recorded as stable=False too
    unstable = df[held & ran & ~df["stable"]].groupby(keys).ngroups
    if unstable:
        _note_above(ax, f"not drawn: {unstable} gain set(s) that break Routh-Hurwitz")
    settled = "tip_error_after_settling" if task else "error_after_settling"
    groups = list(ok.groupby(keys))
    for (kp, kd, ki), group in groups[:: max(1, len(groups) // 8)]:
        group = group.sort_values(x_key)
        ax.plot(group[x_key], group[settled], "o-", label=f"kp={kp:.3g} kd={kd:.3g} ki={ki:.3g}")
    ax.set_xlabel(ROBUSTNESS[x_key])
    ax.set_ylabel("tip error after settling [m]" if task else "error after settling [rad]")
    ax.set_yscale("log")
    drawn_legend(ax, fontsize=7)
    return fig


def _best_gains(study: Study, df: pd.DataFrame, nominal: pd.DataFrame, paper: list[dict[str, Any]], j0: str,
                primary: str, *, task: bool) -> list[str]:
    """The report's heading and its table: the best gains found beside the ``paper``'s (or the base's)."""
    energy_cap = max(row["feedback_energy"] for row in paper)
    candidates = nominal[(nominal["feedback_energy"] <= energy_cap) & nominal["stable"]]
    finite = candidates[np.isfinite(candidates[primary])]
    best = (finite.sort_values([primary, "feedback_energy"]) if len(finite)
            else candidates.sort_values("error_after_settling")).head(1)
    if task:
        lines = [f"# Study {study.name}: {_counts(df)}", "",
                 f"Base scenario: {study.base.name}; the tip's gains on every axis; nominal disturbance and "
                 "model; errors measured on the plant as the loop ran.", "",
                 "| gains | tip k_p | k_d | k_i | tip RMS error [mm] | tip error after settling [mm] | "
                 "RCM max error [mm] | feedback energy [N²m²s] | total energy [N²m²s] | peak torque [N m] |",
                 "|---|---|---|---|---|---|---|---|---|---|"]
    else:
        lines = [f"# Study {study.name}: {_counts(df)}", "",
                 f"Base scenario: {study.base.name}; nominal disturbance, amplitude and model.", "",
                 f"| gains | k_p | k_d | k_i | {rejection_header(study.band)} | max error after settling [rad] "
                 "| feedback energy [N²m²s] | total energy [N²m²s] | peak torque [N m] |",
                 "|---|---|---|---|---|---|---|---|---|"]
    event = {} if task else _event(study)
    for row in paper:
        lines.append(_gains_line(row["label"], row, j0, event, task=task))
    for row in best.to_dict("records"):
        lines.append(_gains_line(f"best found (feedback energy <= {energy_cap:.5g})", row, j0, event, task=task))
    lines += ["", "Feedback energy: int |u - u_ff|² dt, u_ff the torque that tracks the reference exactly without "
              "disturbance: what the gains cost, and what the Pareto front and the best found are judged by. "
              "Total energy: int |u|² dt, dominated by the gravity compensation every gain set pays alike."]
    if not task:
        lines += ["", rejection_note(study.band)]
    return lines


def study_runs(study: Study, *, rejection: bool = True) -> str:
    """The report's sentence on how the study ran each point: duration, step, band and hold.

    The energies are integrals over the run, so a point's energy compares only with runs of the same length:
    the sentence says so, and how long the base scenario runs on its own when the study shortens or lengthens it
    (the paper's Fig. 7 runs 30 s in ``lapgrasp paper``'s ``metrics.md``, 10 s in ``section5-gains``).

    Args:
        study: The study.
        rejection: Say the rejection time's band and hold (a joint-space study's; a task-space study's report
            judges the tip's settled error instead).

    Returns:
        One Markdown paragraph.
    """
    settings = study.base.build().settings
    duration, dt, control_dt = settings["duration"], settings["dt"], settings.get("control_dt")
    text = (f"Each point runs {duration:g} s at dt = {dt:g} s"
            + (f" (control every {control_dt:g} s)" if control_dt else "")
            + f", {settings['integrator']} integrator.")
    if rejection:
        text += (f" Rejection band {study.band:g} rad, held the last {100 * DEFAULT_HOLD:g} % of the run "
                 f"({DEFAULT_HOLD * duration:g} s).")
    else:
        text += f" The error after settling is the largest over the last {100 * DEFAULT_HOLD:g} % of the run."
    text += f" Energies are integrals over the {duration:g} s run: they compare only with runs of that length"
    try:
        own = load_scenario(str(study.spec["base"])).build().settings
    except (LapgraspError, KeyError, OSError, ValueError):  # the base as the study resolved it is what ran
        own = settings
    if own["duration"] != duration:
        text += (f"; {study.base.name} on its own runs {own['duration']:g} s"
                 + (f" with {own['integrator']}" if own["integrator"] != settings["integrator"] else "")
                 + f" (as in `lapgrasp paper`'s metrics.md), so its energies there differ: the total, mostly "
                 f"gravity compensation, grows about in proportion to the run (about {own['duration'] / duration:.3g}"
                 "x these), the feedback energy less (it is mostly the transient's)")
    return text + "."


def _event(study: Study) -> dict[str, Any]:
    """What the study's rejection times count from: ``event`` and ``event_time`` [s], as a run's info has them.

    The base scenario's step disturbance's onset or payload's grasp (:func:`lapgrasp.simulation.rejection_event`),
    every point's; empty when the times count from the start.
    """
    from ..simulation import rejection_event

    setup = study.base.build()
    dt, steps = setup.settings["dt"], round(setup.settings["duration"] / setup.settings["dt"])
    payload = setup.settings.get("payload")
    t = np.arange(steps + 1, dtype=float) * dt
    k, what = rejection_event(setup.disturbance, None if payload is None else round(payload.t0 / dt), t)
    return {} if what is None else {"event": what, "event_time": float(t[k])}


def _gains_line(label: str, row: Mapping[str, Any], j0: str, event: Mapping[str, Any], *, task: bool) -> str:
    """One row of the report's table: a gain set ``row`` named ``label``, and what it achieved.

    Args:
        label: The row's name.
        row: The gain set's study row.
        j0: The joint (or task axis) whose gains the row shows.
        event: What the rejection time counts from (:func:`_event`).
        task: A task-space study's row (the tip's errors, no rejection time).
    """
    gains = f"| {label} | {row[f'kp_{j0}']:.4g} | {row[f'kd_{j0}']:.4g} | {row[f'ki_{j0}']:.4g} | "
    if task:
        return (gains + f"{1e3 * row['tip_rms_error']:.4g} | {1e3 * row['tip_error_after_settling']:.4g} | "
                f"{1e3 * row['rcm_max_error']:.3g} | {row['feedback_energy']:.5g} | {row['control_energy']:.5g} | "
                f"{row['peak_torque']:.4g} |")
    return (gains + f"{rejection_text(row['rejection_time'], event)} | {row['error_after_settling']:.3g} | "
            f"{row['feedback_energy']:.5g} | {row['control_energy']:.5g} | {row['peak_torque']:.4g} |")
