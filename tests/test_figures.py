"""Figures that tell the truth: every legend entry has a drawn mark, an inf is said, unstable gains are not lines."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import QuadMesh

from lapgrasp.cli import main
from lapgrasp.plots import has_finite_mark


def _legend_entries_without_marks(fig):
    missing = []
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        handles = dict(zip(ax.get_legend_handles_labels()[1], ax.get_legend_handles_labels()[0], strict=True))
        for text in legend.get_texts():
            handle = handles.get(text.get_text())
            if handle is None or not has_finite_mark(handle):
                missing.append(text.get_text())
    return missing


def test_a_study_report_draws_what_its_legends_say(tmp_path, saved_figures):
    # 2 s runs: most points do not settle within the band (rejection time inf); ki = 20 breaks Routh-Hurwitz
    # (kd kp = 4.2 kp <= 20 for kp <= 4.76)
    study = tmp_path / "s.toml"
    study.write_text('name = "s"\nbase = "paper-fig7"\nmethod = "grid"\nduration = 2.0\nintegrator = "euler"\n'
                     '[parameters]\nkp = { values = [0.5, 2.4, 12.0] }\nki = { values = [0.5, 1.0, 20.0] }\n'
                     'disturbance_scale = { values = [0.5, 1.0] }\n')
    assert main(["sweep", str(study), "--out", str(tmp_path / "s.parquet"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "s.parquet"), "--out", str(tmp_path / "report")]) == 0
    assert {"pareto.png", "disturbance.png"} <= set(saved_figures)
    for name, fig in saved_figures.items():
        assert _legend_entries_without_marks(fig) == [], name
    notes = [t.get_text() for ax in saved_figures["pareto.png"].axes for t in ax.texts]
    assert any("not settled within" in n and "rejection time inf" in n for n in notes), notes
    lines = [line.get_label() for ax in saved_figures["disturbance.png"].axes for line in ax.get_lines()]
    assert lines and not any("ki=20" in label and ("kp=0.5" in label or "kp=2.4" in label) for label in lines)
    notes = [t.get_text() for ax in saved_figures["disturbance.png"].axes for t in ax.texts]
    assert any("break Routh-Hurwitz" in n for n in notes), notes
    # the heatmaps: the unstable cells (k_i = 20 at k_p = 0.5 and 2.4) are marked and out of the colour scale
    heat = saved_figures["heatmaps.png"]
    marks = [c for ax in heat.axes for c in ax.collections if c.get_label().startswith("Routh-Hurwitz unstable")]
    assert len(marks) == 2 and all(len(c.get_offsets()) == 2 for c in marks)  # both panels, two cells each
    energy = next(c for ax in heat.axes if ax.get_title().startswith("energy") for c in ax.collections
                  if isinstance(c, QuadMesh))
    cells = np.ma.filled(np.ma.asarray(energy.get_array(), dtype=float).reshape(3, 3), np.nan)  # (k_i, k_p)
    assert np.isnan(cells[2, :2]).all() and np.isfinite(cells[2, 2]) and np.isfinite(cells[:2]).all(), cells


def test_compare_figures_mark_coinciding_laws_and_floor_their_log_axes(tmp_path, saved_figures):
    assert main(["compare", "--short", "--plant", "section5", "--out", str(tmp_path), "--quiet",
                 "--workers", "1"]) == 0
    for name, fig in saved_figures.items():
        assert _legend_entries_without_marks(fig) == [], name
    constant = saved_figures["section5-constant.png"]
    labels = [t.get_text() for ax in constant.axes for t in ax.get_legend().get_texts()]
    # the torque-level integral with and without back-calculation reject the same unsaturated tremor alike
    assert any("(coincides with integral, torque level)" in label for label in labels), labels
    for name in ("section5-constant.png", "section5-model-error.png"):
        for ax in saved_figures[name].axes:
            assert ax.get_yscale() == "log" and ax.get_ylim()[0] >= 1e-12 / 2, name
            for line in ax.get_lines():
                assert min(line.get_ydata()) >= 1e-12, (name, line.get_label())  # round-off is not drawn as signal
            assert any("round-off below" in t.get_text() for t in ax.get_legend().get_texts()), name
