"""The paper's Section 5: its claims checked on the reproduced runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lapgrasp.experiments.paper import PAPER_SCENARIOS, predicted_error, reproduce
from lapgrasp.plots import has_finite_mark
from lapgrasp.results import DEFAULT_BAND


@pytest.fixture(scope="module")
def reproduction():
    return reproduce()


def test_every_claim_holds(reproduction):
    assert len(reproduction.claims) == 6
    for claim in reproduction.claims:
        assert claim.holds, f"{claim.text}: {claim.evidence}"


def test_fig6_error_decays_below_a_micro_radian(reproduction):
    assert reproduction.results["paper-fig6"].error_after(15.0) < 1e-6  # [rad]


def test_pd_error_is_the_linear_prediction(reproduction):
    sc, res = reproduction.scenarios["paper-pd-disturbed"], reproduction.results["paper-pd-disturbed"]
    np.testing.assert_allclose(res.error, predicted_error(sc, res), atol=1e-6)  # [rad]


def test_integral_action_and_its_residual(reproduction):
    r = reproduction.results
    # torque-level integral: decaying to zero (slowest mode e^(-0.29 t))
    assert r["paper-fig8-torque-integral"].error_after(25.0) < 1e-3
    assert r["paper-fig8-torque-integral"].error_after(25.0) < 0.2 * r["paper-fig8"].error_after(25.0)
    # acceleration-level integral: a periodic residual that does not decay
    late, later = r["paper-fig8"].error_after(20.0), r["paper-fig8"].error_after(27.0)
    assert later > 0.7 * late > 1e-3


def test_with_the_papers_law_only_fig8_settles_within_the_band(reproduction):
    r = reproduction.results
    f7, f8 = r["paper-fig7"], r["paper-fig8"]
    # Fig. 7's periodic residual never stays within the band; Fig. 8's does from 14.0 s
    assert f7.rejection_time(DEFAULT_BAND) == math.inf
    assert f7.error_after(0.75 * f7.duration) == pytest.approx(0.0448, abs=5e-4)  # [rad], beside "not settled"
    assert f8.rejection_time(DEFAULT_BAND) == pytest.approx(14.03, abs=0.01)  # [s]
    assert f8.error_after(0.75 * f8.duration) < DEFAULT_BAND
    # what the hold removes: without it Fig. 7 "settled" 0.13 s before the end, in a dip of its residual
    assert f7.duration - f7.rejection_time(DEFAULT_BAND, hold=0.0) == pytest.approx(0.13, abs=0.01)
    # the torque-level integral: both settle, Fig. 8's gains first
    t7 = r["paper-fig7-torque-integral"].rejection_time(DEFAULT_BAND)
    t8 = r["paper-fig8-torque-integral"].rejection_time(DEFAULT_BAND)
    assert t7 == pytest.approx(18.67, abs=0.01) and t8 == pytest.approx(14.49, abs=0.01)  # [s]
    claim = next(c for c in reproduction.claims if c.text.startswith("Fig. 8's high gains reject"))
    assert claim.holds and "Fig. 7 is not settled" in claim.evidence and "from 14.0 s" in claim.evidence
    assert "from 18.7 s (Fig. 7 gains) and 14.5 s (Fig. 8 gains)" in claim.evidence
    assert "ratio" not in claim.evidence


def test_high_gains_cost_more(reproduction):
    f7, f8 = reproduction.results["paper-fig7"], reproduction.results["paper-fig8"]
    assert f8.peak_torque() > 1.5 * f7.peak_torque()
    assert f8.feedback_energy() > 1.2 * f7.feedback_energy()


def test_outputs_are_written(reproduction, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    figures = {}
    original = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        figures[Path(fname).name.lstrip(".").split(".png")[0]] = self  # its stem (an atomic write's too)
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    written = reproduction.write(tmp_path)
    # Figs. 7 and 8 compare on one error and one torque scale (their last two panels), and say so; Fig. 9's
    # two panels share one torque axis
    for panel in (-2, -1):
        assert figures["fig7"].axes[panel].get_ylim() == figures["fig8"].axes[panel].get_ylim()
    assert "shared with Fig. 8" in figures["fig7"].get_suptitle()
    assert figures["fig9"].axes[0].get_ylim() == figures["fig9"].axes[1].get_ylim()
    for name, fig in figures.items():  # no legend entry without a drawn mark
        for ax in fig.axes:
            if ax.get_legend() is not None:
                handles, labels = ax.get_legend_handles_labels()
                assert all(has_finite_mark(h) for h in handles), (name, labels)
    names = {p.name for p in written}
    for stem in ("fig6", "fig7", "fig8", "pd-disturbed"):
        assert f"{stem}.png" in names and f"{stem}.csv" in names
    assert {"fig9.png", "residual.png", "metrics.md"} <= names
    with Image.open(tmp_path / "fig9.png") as img:
        assert img.size[0] > 500 and np.unique(np.asarray(img.convert("L"))).size > 10  # a drawn figure
    report = (tmp_path / "metrics.md").read_text()
    for name in PAPER_SCENARIOS:
        assert f"| {name} |" in report
    assert "-0.294+0.436j" in report and "UNSTABLE" not in report
    assert "| paper-fig7 |" in report and "| not settled |" in report  # Fig. 7's row, with the hold in its head
    assert "rejection time [s] to 0.01 rad, held the last 25 % of the run" in report


def test_every_figure_title_names_the_law_that_ran(reproduction, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from lapgrasp.controllers import CONTROLLERS

    figures = {}
    original = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        figures[Path(fname).name.lstrip(".").split(".png")[0]] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    reproduction.write(tmp_path)
    torque, acceleration = CONTROLLERS["computed-torque-torque-integral"].name, CONTROLLERS[
        "computed-torque-integral"].name
    for name in ("paper-fig7-torque-integral", "paper-fig8-torque-integral"):
        title = figures[name].get_suptitle()
        assert reproduction.scenarios[name].build().controller.describe() in title, title
        assert torque in title and "eq. 7-8" not in title.replace("instead of eq. 7-8", ""), title
    for stem, name in (("fig7", "paper-fig7"), ("fig8", "paper-fig8"), ("fig6", "paper-fig6")):
        assert reproduction.scenarios[name].build().controller.describe() in figures[stem].get_suptitle()
    assert acceleration in figures["fig9"].get_suptitle()
    assert acceleration in figures["residual"].get_suptitle() and torque in figures["residual"].get_suptitle()
