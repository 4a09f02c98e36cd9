"""`lapgrasp compare`: the table and figures, and the findings the README states."""

from __future__ import annotations

import json

import pytest

from lapgrasp.cli import main
from lapgrasp.experiments.compare import KINDS, CompareError, _run_one, run_comparison

PD, ACC, TORQUE, BACKCALC, OBS, OBS10 = (k.label for k in KINDS)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "out"
    assert main(["compare", "--out", str(out), "--quiet", "--workers", "2"]) == 0
    rows = json.loads((out / "compare.json").read_text())
    return out, {(r["plant"], r["controller"]): r for r in rows}


def test_writes_one_table_and_the_figures(compared):
    out, rows = compared
    report = (out / "compare.md").read_text()
    table = [line for line in report.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 2 * len(KINDS)  # header, then a row per plant and controller
    assert "8-12 Hz tremor: measured [dB]" in table[0] and "model x1.5: residual [rad]" in table[0]
    for plant in ("section5", "grasper"):
        for name in ("constant", "tremor", "saturation", "model-error"):
            png = out / f"{plant}-{name}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert len(rows) == 2 * len(KINDS)


def test_measured_attenuation_equals_the_transfer_functions(compared):
    _, rows = compared
    for (plant, label), r in rows.items():
        assert r["tremor_db"] == pytest.approx(r["tremor_db_predicted"], abs=0.3), (plant, label)  # [dB]
        if plant == "grasper":
            assert r["tool_db"] == pytest.approx(r["tool_db_predicted"], abs=0.3), label
        else:
            assert r["tool_db"] is None


def test_findings(compared):
    _, rows = compared
    s5, gr = (lambda label: rows[("section5", label)]), (lambda label: rows[("grasper", label)])
    # constant tremor: PD keeps an error, the paper's integral a residual where M varies, the others none
    assert s5(PD)["constant_residual"] > 0.05
    assert s5(ACC)["constant_residual"] > 1e-3  # [rad]
    for label in (TORQUE, OBS, OBS10):
        assert s5(label)["constant_residual"] < 1e-9
    # 8-12 Hz: nothing at the Section 5 bandwidth; on the grasper the faster observer gains > 15 dB
    assert abs(s5(ACC)["tremor_db"]) < 1.0
    assert gr(OBS10)["tremor_db"] < gr(TORQUE)["tremor_db"] - 15 and gr(OBS10)["tool_db"] < gr(TORQUE)["tool_db"] - 15
    # at equal poles the observer's nominal transfer function is the integral's
    assert gr(OBS)["tremor_db_predicted"] == pytest.approx(gr(TORQUE)["tremor_db_predicted"], abs=0.05)
    # saturation: the integral winds up; back-calculation and the observer do not
    for row in (s5, gr):
        assert row(TORQUE)["saturated"] > 0 and row(BACKCALC)["saturated"] > 0
        assert row(BACKCALC)["saturation_overshoot"] < 0.5 * row(TORQUE)["saturation_overshoot"]
        assert row(OBS)["saturation_overshoot"] < 0.2 * row(TORQUE)["saturation_overshoot"]
    # model error: PD degrades by orders of magnitude more than integral action or the observer
    assert gr(PD)["model_error_worst"] > 100 * gr(TORQUE)["model_error_worst"]
    assert s5(OBS10)["model_error_worst"] < 0.2 * s5(TORQUE)["model_error_worst"]


def test_worker_processes_give_the_numbers_of_this_process(compared):
    _, rows = compared  # the command ran in worker processes (one per core)
    row, _ = _run_one("grasper", len(KINDS) - 1, short=False)
    assert json.loads(json.dumps(row)) == rows[("grasper", OBS10)]


def test_bad_input_is_refused_before_any_work(tmp_path, capsys):
    with pytest.raises(CompareError, match="unknown plant 'panda'; choose from section5, grasper"):
        run_comparison(plant_keys=("panda",))
    with pytest.raises(CompareError, match="workers must be an integer >= 1, got 0"):
        run_comparison(workers=0)
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert main(["compare", "--out", str(target)]) == 2
    assert "is a file; give a folder" in capsys.readouterr().err
    assert target.read_text() == "keep me"


def test_compare_json_is_strict_json(compared):
    """No Infinity or NaN tokens, which strict parsers and browsers refuse: a non-finite number is null."""
    out, rows = compared

    def refuse(token):
        raise ValueError(f"compare.json holds {token}")

    json.loads((out / "compare.json").read_text(), parse_constant=refuse)
