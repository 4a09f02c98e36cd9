"""A task-space run's outputs lead with its task: the table, the .md and the figure of ``lapgrasp simulate``."""

from __future__ import annotations

import contextlib
import io
import re

import matplotlib.pyplot as plt
import pytest
from PIL import Image

from lapgrasp.cli import main
from lapgrasp.plots import TASK_PANELS
from lapgrasp.results import SimulationResult, metrics_table, run_table
from lapgrasp.scenarios import SCENARIO_DIR

SCENARIO = "panda-trocar-suture"
#: The task's rows, first, in this order, each in mm; then the torques against their limits.
TASK_ROWS = ["tip RMS error [mm]", "tip max error [mm]", "tip max error after settling [mm]", "RCM RMS error [mm]",
             "RCM max error [mm]", "peak torque / limit", "saturated"]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``lapgrasp simulate`` of a 0.3 s panda-trocar-suture: (its stdout, its output folder)."""
    root = tmp_path_factory.mktemp("task_outputs")
    text = (SCENARIO_DIR / f"{SCENARIO}.toml").read_text()
    short, count = re.subn(r"(?m)^duration = .*$", "duration = 0.3", text)
    assert count == 1
    scenario = root / f"{SCENARIO}.toml"
    scenario.write_text(short)
    out = root / "out"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(["simulate", str(scenario), "--out", str(out)]) == 0
    return buffer.getvalue(), out


def _table_rows(text: str) -> list[list[str]]:
    """The cells of a Markdown table's rows, the heading and the rule left out."""
    lines = [line for line in text.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]


def test_the_printed_table_leads_with_the_tip_and_rcm_errors_in_mm_and_labels_the_posture(simulated):
    stdout, _ = simulated
    rows = _table_rows(stdout)
    assert [label for label, _ in rows[:len(TASK_ROWS)]] == TASK_ROWS
    values = dict(rows)
    assert 0 < float(values["tip RMS error [mm]"]) < 5  # a millimetre, not metres nor radians
    assert 0 < float(values["RCM max error [mm]"]) < 0.5
    assert 0 < float(values["peak torque / limit"].split()[0]) < 1
    assert values["saturated"].endswith("% of samples")
    joint = [label for label, _ in rows[len(TASK_ROWS):] if "[rad]" in label or "rad," in label]
    assert joint and all(label.startswith("posture ") for label in joint)  # last, and named as posture errors
    assert rows[-1][0].startswith("posture rejection time")


def test_the_md_holds_the_same_table(simulated):
    stdout, out = simulated
    md = (out / f"{SCENARIO}.md").read_text()
    assert [label for label, _ in _table_rows(md)[:len(TASK_ROWS)]] == TASK_ROWS
    assert _table_rows(md) == _table_rows(stdout)


def test_the_figure_has_at_most_six_panels_and_fits_a_screen(simulated):
    _, out = simulated
    width, height = Image.open(out / f"{SCENARIO}.png").size
    assert height <= 1400 and width <= 1400
    result = SimulationResult.load(out / f"{SCENARIO}.csv")
    figure = result.plot()
    axes = [ax for ax in figure.axes if ax.has_data()]
    assert len(figure.axes) == TASK_PANELS <= 6
    assert "tip error" in axes[0].get_ylabel() and "RCM" in axes[1].get_ylabel()
    assert "posture" in axes[-1].get_ylabel()
    assert all(ax.get_legend() is not None for ax in axes)
    assert len(axes[2].get_legend().get_texts()) == len(result.joint_names)  # the joints overlaid, named
    plt.close(figure)


def test_a_joint_space_run_keeps_its_table_and_figure(simulated):
    _, out = simulated
    result = SimulationResult.load(out / f"{SCENARIO}.csv")
    joint = result.with_changes(info=dict(result.info, task_space=False))
    assert run_table("run", joint) == metrics_table({"run": joint})
    figure = joint.plot()
    assert len(figure.axes) == len(joint.joint_names) + 2
    plt.close(figure)
