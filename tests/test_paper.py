"""The paper's Section 5: its claims checked on the reproduced runs."""

from __future__ import annotations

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


def test_high_gains_reject_faster_and_cost_more(reproduction):
    f7, f8 = reproduction.results["paper-fig7"], reproduction.results["paper-fig8"]
    assert f8.rejection_time(DEFAULT_BAND) < 0.6 * f7.rejection_time(DEFAULT_BAND)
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
