"""Reports of a gain study: heatmaps, the Pareto front, and the best gains.

:func:`write_report` reads a study's Parquet table and writes

- ``heatmaps.png``: rejection time and control energy over (k_p, k_i), one
  column per k_d, with the Routh-Hurwitz boundary k_d k_p = k_i drawn;
- ``pareto.png``: energy against rejection time, the non-dominated points marked;
- ``disturbance.png``: error after settling against disturbance magnitude at several gains;
- ``report.md``: the best gains found beside the paper's Fig. 7 and Fig. 8 gains,
  run on the same base scenario, with rejection time and energy side by side.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from ._io import require
from .description import atomic_write_text
from .plots import drawn_legend
from .studies import MAX_POINTS, Study, StudyError, _first_line, from_mapping, parts_dir, run_rows

PAPER_GAINS = {"paper Fig. 7": (2.4, 4.2, 1.0), "paper Fig. 8": (12.0, 21.0, 5.0)}


def read_results(path: str | Path):
    """``(study, table)`` of a results file written by :func:`lapgrasp.studies.run_study`.

    Raises:
        StudyError: no such file, an unfinished sweep, or a file that is not a study table; one line.
    """
    require("pyarrow", "studies", "a study report")
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        parts = parts_dir(path)
        if not path.exists() and parts.is_dir():
            raise StudyError(f"{path} is unfinished: its finished chunks are in {parts}; rerun the same "
                             f"`lapgrasp sweep STUDY --out {path}` to finish it")
        raise StudyError(f"{path}: no such results file; run `lapgrasp sweep STUDY --out {path}` first")
    try:
        table = pq.read_table(path)
    except Exception as e:  # noqa: BLE001 - pyarrow raises many types on a file that is not Parquet
        raise StudyError(f"{path}: not a lapgrasp study table: not a readable Parquet file ({_first_line(e)})") from e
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


REQUIRED = ("rms_error", "max_error", "error_after_settling", "rejection_time", "control_energy", "peak_torque",
            "stable", "diverged", "status", "reason")


def _nominal(df):
    """The points that succeeded at the nominal disturbance, amplitude and model (or the nearest present)."""
    ok = df[df["status"] == "ok"]
    mask = np.ones(len(ok), bool)
    for key in ("disturbance_scale", "amplitude_scale", "mismatch"):
        values = ok[key].to_numpy()
        if values.size:
            mask &= values == values[np.argmin(np.abs(values - 1.0))]
    return ok[mask]


def _counts(df) -> str:
    return (f"{len(df)} points ({int((df['status'] == 'ok').sum())} ok, {int((df['status'] == 'diverged').sum())} "
            f"diverged, {int((df['status'] == 'failed').sum())} failed)")


def _nothing_succeeded(study: Study, df, out: Path) -> list[Path]:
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


def pareto_front(energy: np.ndarray, time: np.ndarray) -> np.ndarray:
    """Mask of the points no other point beats in both energy and rejection time."""
    finite = np.isfinite(energy) & np.isfinite(time)
    idx = np.flatnonzero(finite)
    order = idx[np.lexsort((energy[idx], time[idx]))]
    mask = np.zeros(energy.size, bool)
    best = np.inf
    for i in order:
        if energy[i] < best:
            mask[i], best = True, energy[i]
    return mask


def paper_points(study: Study) -> list[dict]:
    """The paper's Fig. 7 and Fig. 8 gains run on the study's base scenario, nominal parameters."""
    import pandas as pd

    joints = study.base.build()[0].joint_names
    base_row = study.points.iloc[0].to_dict()
    rows = []
    for label, (kp, kd, ki) in PAPER_GAINS.items():
        row = dict(base_row, disturbance_scale=1.0, amplitude_scale=1.0, mismatch=1.0)
        for j in joints:
            row.update({f"kp_{j}": kp, f"kd_{j}": kd, f"ki_{j}": ki})
        row["point"], row["label"] = -1, label
        rows.append(row)
    out = run_rows(study, pd.DataFrame(rows).drop(columns="label"), threads=2)
    for row, label in zip(out, PAPER_GAINS, strict=True):
        row["label"] = label
    return out


def write_report(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Write the report of the study table ``results`` into ``out_dir``."""
    study, df = read_results(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    joints = study.base.build()[0].joint_names
    j0 = joints[0]
    if not (df["status"] == "ok").any():
        return _nothing_succeeded(study, df, out)
    nominal = _nominal(df)
    written = []

    # heatmaps over (kp, ki) per kd
    kds = sorted(nominal[f"kd_{j0}"].unique())
    fig = Figure(figsize=(5 * len(kds), 8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(2, len(kds), squeeze=False))
    for col, kd in enumerate(kds):
        sub = nominal[nominal[f"kd_{j0}"] == kd]
        kps, kis = np.sort(sub[f"kp_{j0}"].unique()), np.sort(sub[f"ki_{j0}"].unique())
        for row, (metric, label) in enumerate((("rejection_time", "rejection time [s]"),
                                               ("control_energy", "energy [N²m²s]"))):
            grid = sub.pivot_table(index=f"ki_{j0}", columns=f"kp_{j0}", values=metric, aggfunc="mean")
            grid = grid.reindex(index=kis, columns=kps)
            values = grid.to_numpy(dtype=float)
            shown = np.where(np.isfinite(values), values, np.nan)
            ax = axes[row, col]
            positive = shown[np.isfinite(shown) & (shown > 0)]
            norm = LogNorm(positive.min(), positive.max()) if positive.size and positive.min() > 0 else None
            mesh = ax.pcolormesh(kps, kis, shown, shading="nearest", norm=norm, cmap="viridis")
            fig.colorbar(mesh, ax=ax, label=label)
            kp_line = np.geomspace(kps.min(), kps.max(), 50)
            ax.plot(kp_line, kd * kp_line, "r--", lw=1.5, label="Routh-Hurwitz: k_d k_p = k_i")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_ylim(kis.min() / 1.2, kis.max() * 1.2)
            ax.set_xlabel("k_p [1/s²]")
            ax.set_ylabel("k_i [1/s³]")
            ax.set_title(f"{label.split(' [')[0]}, k_d = {kd:g}", fontsize=10)
            if metric == "rejection_time":
                ax.text(0.02, 0.98, f"white: never within {study.band:g} rad", transform=ax.transAxes, va="top",
                        fontsize=7)
            drawn_legend(ax, loc="lower right", fontsize=7)
    fig.savefig(out / "heatmaps.png", dpi=100)
    written.append(out / "heatmaps.png")

    # Pareto front
    energy, rtime = nominal["control_energy"].to_numpy(), nominal["rejection_time"].to_numpy()
    front = pareto_front(energy, rtime)
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    finite = np.isfinite(rtime) & np.isfinite(energy)
    ax.scatter(rtime[finite], energy[finite], s=10, c="0.6", label="points")
    order = np.argsort(rtime[front])
    ax.plot(rtime[front][order], energy[front][order], "o-", c="C3", label="Pareto front")
    paper = paper_points(study)
    for row in paper:
        ax.scatter([row["rejection_time"]], [row["control_energy"]], marker="*", s=150, label=row["label"])
    never = int((~finite).sum()) + sum(1 for row in paper if not np.isfinite(row["rejection_time"]))
    if never:  # an inf is said, not dropped silently
        ax.text(0.02, 0.98, f"not drawn: {never} point(s) never within {study.band:g} rad (rejection time inf)",
                transform=ax.transAxes, va="top", fontsize=8)
    ax.set_xlabel(f"rejection time to {study.band:g} rad [s]")
    ax.set_ylabel("control energy [N²m²s]")
    drawn_legend(ax, fontsize=8)
    fig.savefig(out / "pareto.png", dpi=100)
    written.append(out / "pareto.png")

    # error against disturbance magnitude at several gains
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    keys = [f"kp_{j0}", f"kd_{j0}", f"ki_{j0}"]
    # Routh-Hurwitz-unstable gain sets are not lines of a rejection plot: they are said, not drawn
    ok = df[(df["status"] == "ok") & (df["mismatch"] == df["mismatch"].iloc[0]) & df["stable"]]
    ran = df["status"].isin(["ok", "diverged"])  # a failed point is recorded as stable=False too
    unstable = df[(df["mismatch"] == df["mismatch"].iloc[0]) & ran & ~df["stable"]].groupby(keys).ngroups
    if unstable:
        ax.text(0.02, 0.98, f"not drawn: {unstable} gain set(s) that break Routh-Hurwitz", transform=ax.transAxes,
                va="top", fontsize=8)
    groups = list(ok.groupby(keys))
    for (kp, kd, ki), group in groups[:: max(1, len(groups) // 8)]:
        group = group.sort_values("disturbance_scale")
        ax.plot(group["disturbance_scale"], group["error_after_settling"], "o-", label=f"kp={kp:.3g} kd={kd:.3g} "
                f"ki={ki:.3g}")
    ax.set_xlabel("disturbance magnitude (x the base)")
    ax.set_ylabel("error after settling [rad]")
    ax.set_yscale("log")
    drawn_legend(ax, fontsize=7)
    fig.savefig(out / "disturbance.png", dpi=100)
    written.append(out / "disturbance.png")

    # the best gains beside the paper's
    energy_cap = max(row["control_energy"] for row in paper)
    candidates = nominal[(nominal["control_energy"] <= energy_cap) & nominal["stable"]]
    finite = candidates[np.isfinite(candidates["rejection_time"])]
    best = (finite.sort_values(["rejection_time", "control_energy"]) if len(finite)
            else candidates.sort_values("error_after_settling")).head(1)
    lines = [f"# Study {study.name}: {_counts(df)}", "",
             f"Base scenario: {study.base.name}; rejection band {study.band:g} rad; nominal disturbance, "
             "amplitude and model.", "",
             "| gains | k_p | k_d | k_i | rejection time [s] | energy [N²m²s] | peak torque [N m] "
             "| error after settling [rad] |",
             "|---|---|---|---|---|---|---|---|"]

    def line(label, row):
        return (f"| {label} | {row[f'kp_{j0}']:.4g} | {row[f'kd_{j0}']:.4g} | {row[f'ki_{j0}']:.4g} | "
                f"{row['rejection_time']:.4g} | {row['control_energy']:.5g} | {row['peak_torque']:.4g} | "
                f"{row['error_after_settling']:.3g} |")

    for row in paper:
        lines.append(line(row["label"], row))
    for row in best.to_dict("records"):
        lines.append(line(f"best found (energy <= {energy_cap:.5g})", row))
    lines += ["", f"Pareto front: {int(front.sum())} of {len(nominal)} nominal points.", ""]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    written.append(out / "report.md")
    return written
