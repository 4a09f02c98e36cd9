"""The study report and the figures it (and the paper) draw: the Pareto front is judged by the feedback energy,
report.md says how the study ran, no note or legend covers another, the adaptive law's estimate is drawn."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lapgrasp.cli import main
from lapgrasp.experiments.compare_payload import PayloadComparison, PayloadPlant, _figure, plot_estimates
from lapgrasp.experiments.paper import reproduce
from lapgrasp.experiments.report import pareto_front, read_results

# 3 s runs: some points settle within the 0.05 rad band, some do not; ki = 20 breaks Routh-Hurwitz for kp <= 4.76
STUDY = ('name = "s"\nbase = "paper-fig7"\nmethod = "grid"\nduration = 3.0\nintegrator = "euler"\nband = 0.05\n'
         '[parameters]\nkp = { values = [0.5, 2.4, 12.0, 30.0] }\nki = { values = [0.5, 3.0, 20.0] }\n'
         'kd = { values = [4.2, 21.0] }\ndisturbance_scale = { values = [0.5, 1.0] }\n')




@pytest.fixture
def report(tmp_path, saved_figures):
    """The study's table, its report folder, and the report's figures by file name."""
    (tmp_path / "s.toml").write_text(STUDY)
    assert main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "s.parquet"), "--quiet"]) == 0
    assert main(["report", str(tmp_path / "s.parquet"), "--out", str(tmp_path / "report")]) == 0
    return tmp_path / "s.parquet", tmp_path / "report", dict(saved_figures)


def overlapping_texts(fig: Figure) -> list[tuple[str, str]]:
    """Pairs of text and legend artists of ``fig`` whose drawn bounding boxes overlap (by their text)."""
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    artists = [*fig.texts, *([fig._suptitle] if fig._suptitle is not None else [])]
    for ax in fig.axes:
        artists += [*ax.texts, ax.title, ax._left_title, ax._right_title]
        if ax.get_legend() is not None:
            artists.append(ax.get_legend())
    drawn = []
    for artist in dict.fromkeys(artists):  # a suptitle is among the figure's texts too
        if not artist.get_visible() or (hasattr(artist, "get_text") and not artist.get_text()):
            continue
        drawn.append((artist, artist.get_window_extent(renderer)))

    def name(artist):
        return artist.get_text() if hasattr(artist, "get_text") else "legend: " + " / ".join(
            t.get_text() for t in artist.get_texts())

    return [(name(a), name(b)) for (a, box_a), (b, box_b) in itertools.combinations(drawn, 2)
            if box_a.overlaps(box_b)]


def test_the_pareto_front_is_against_the_feedback_energy_and_the_table_has_both(report):
    table, _, figures = report
    _, df = read_results(table)
    nominal = df[(df["status"] == "ok") & (df["disturbance_scale"] == 1.0)]
    front = pareto_front(nominal["feedback_energy"].to_numpy(), nominal["rejection_time"].to_numpy())
    ax = figures["pareto.png"].axes[0]
    assert "feedback energy" in ax.get_ylabel()
    line = next(line for line in ax.get_lines() if line.get_label() == "Pareto front")
    x, y = line.get_xydata().T
    order = np.argsort(nominal["rejection_time"].to_numpy()[front])
    np.testing.assert_allclose(y, nominal["feedback_energy"].to_numpy()[front][order])
    np.testing.assert_allclose(x, nominal["rejection_time"].to_numpy()[front][order])
    # the feedback energy is a small part of the total (gravity compensation): the front is not the total's
    assert (nominal["feedback_energy"] < 0.2 * nominal["control_energy"]).all()
    md = (report[1] / "report.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| gains"))
    assert "| feedback energy [N²m²s] | total energy [N²m²s] |" in header
    assert "best found (feedback energy <=" in md


def test_report_md_says_how_long_the_study_ran_its_step_band_and_hold(report):
    md = (report[1] / "report.md").read_text()
    runs = next(line for line in md.splitlines() if line.startswith("Each point runs"))
    assert "runs 3 s at dt = 0.001 s" in runs and "euler" in runs
    assert "Rejection band 0.05 rad, held the last 25 % of the run (0.75 s)" in runs
    # why its energies are not metrics.md's: the base scenario on its own runs 30 s
    assert "paper-fig7 on its own runs 30 s" in runs and "metrics.md" in runs


def test_no_note_or_legend_of_the_reports_figures_covers_another(report):
    figures = report[2]
    assert {"heatmaps.png", "pareto.png", "disturbance.png"} <= set(figures)
    notes = [t.get_text() for t in figures["disturbance.png"].axes[0].texts]
    assert any("break Routh-Hurwitz" in n for n in notes), notes  # the note is there, and nothing covers it
    for name, fig in figures.items():
        assert overlapping_texts(fig) == [], name


def test_no_note_or_legend_of_the_papers_figures_covers_another(tmp_path, saved_figures):
    reproduce().write(tmp_path)
    assert {"fig7.png", "fig9.png", "residual.png"} <= set(saved_figures)
    for name, fig in saved_figures.items():
        assert overlapping_texts(fig) == [], name


def test_the_overlap_check_sees_a_note_under_a_legend():
    fig = Figure(figsize=(5, 4))
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="a line")
    ax.legend(loc="upper left")
    ax.text(0.02, 0.98, "a note", transform=ax.transAxes, va="top")
    assert overlapping_texts(fig) == [("a note", "legend: a line")]


def _synthetic(t0: float = 2.0) -> tuple[PayloadComparison, PayloadPlant]:
    from lapgrasp.scenarios import load_scenario

    robot, _, reference = load_scenario("section5-excite").build()[:3]
    plant = PayloadPlant("section5", "Section 5 plant, tip payload", robot, 5.0, reference, 1e-3, t0, 6.0, 1.0)
    t = np.linspace(0.0, 6.0, 61)
    before, after = np.array([1.0, 0.5, 2.0]), np.array([1.5, 0.5, 2.6])
    est = before + (after - before) * np.clip(1 - np.exp(-(t[:, None] - t0)), 0, None)
    e = 1e-3 * np.ones_like(t)
    comparison = PayloadComparison(
        curves={"section5": {0.5: {"PD (eq. 13)": (t, e, None),
                                   "adaptive (Slotine-Li)": (t, e, np.abs(est - after).sum(axis=1) / 4.1)}}},
        plants=[plant], estimates={"section5": {0.5: (t, est, before, after, ("a", "b", "c"))}})
    return comparison, plant


def test_the_adaptive_figure_draws_the_estimate_against_the_plant_before_and_after_the_grasp():
    comparison, plant = _synthetic()
    fig = _figure(comparison, plant)
    ax = fig.axes[2]
    t, est, before, after, _ = comparison.estimates["section5"][0.5]
    lines = {line.get_label(): line for line in ax.get_lines()}
    for k, name in enumerate("abc"):
        np.testing.assert_allclose(lines[f"estimate {name}"].get_ydata(), est[:, k])
    grasp = lines["grasp at t0 = 2 s"]
    np.testing.assert_allclose(grasp.get_xdata(), [plant.t0, plant.t0])
    segments = np.concatenate([c.get_segments() for c in ax.collections])  # the plant's values, (start, end)
    for k in range(3):
        assert any(np.allclose(s, [[0.0, before[k]], [plant.t0, before[k]]]) for s in segments), k
        assert any(np.allclose(s, [[plant.t0, after[k]], [6.0, after[k]]]) for s in segments), k
    legend = [text.get_text() for text in ax.get_legend().get_texts()]
    assert {"grasp at t0 = 2 s", "plant before the grasp", "plant after the grasp (with the payload)"} <= set(legend)
    assert overlapping_texts(fig) == []


def test_plot_estimates_names_the_parameters_it_is_not_told():
    fig = Figure()
    ax = fig.subplots()
    t = np.linspace(0, 1, 5)
    plot_estimates(ax, t, np.ones((5, 2)), np.zeros(2), np.ones(2), t0=0.5)
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert labels[:2] == ["estimate theta_1", "estimate theta_2"] and "grasp at t0 = 0.5 s" in labels
