"""Gain studies: layout, executors, resumption after SIGKILL, Dask, reports."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from lapgrasp.cli import main
from lapgrasp.report import pareto_front
from lapgrasp.studies import (
    MAX_POINTS,
    StudyError,
    from_mapping,
    load_study,
    run_chunk,
    run_study,
)

TINY = """name = "tiny"
base = "paper-fig7"
method = "grid"
chunk_size = 2
duration = {duration}
integrator = "euler"
band = 0.05

[parameters]
kp = {{ min = 2.0, max = 20.0, count = 5, log = true }}
ki = {{ min = 0.5, max = 8.0, count = 4, log = true }}
disturbance_scale = {{ values = [1.0, 2.0] }}
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(duration=1.0))
    return path


@pytest.fixture
def reference_table(tiny, tmp_path):
    return run_study(load_study(tiny), tmp_path / "reference.parquet", threads=1)  # 1: steady on a busy machine


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    a, b = (x.drop(columns="run_time").sort_values("point").reset_index(drop=True) for x in (a, b))
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_grid_layout_and_per_joint_gains(tiny):
    study = load_study(tiny)
    assert len(study.points) == 5 * 4 * 2
    np.testing.assert_allclose(sorted(study.points["kp_joint1"].unique()), np.geomspace(2, 20, 5))
    np.testing.assert_array_equal(study.points["kd_joint1"], 4.2)  # from the base scenario
    spec = {"base": "paper-fig7", "parameters": {"kp_joint2": {"values": [1.0, 3.0]}}}
    per_joint = from_mapping(spec)
    np.testing.assert_array_equal(per_joint.points["kp_joint1"], 2.4)
    np.testing.assert_array_equal(per_joint.points["kp_joint2"], [1.0, 3.0])


@pytest.mark.parametrize("method", ["random", "lhs"])
def test_sampled_layouts_are_seeded_and_in_range(method):
    spec = {"base": "paper-fig7", "method": method, "samples": 50, "seed": 3,
            "parameters": {"kp": {"min": 1.0, "max": 10.0}, "mismatch": {"min": 0.5, "max": 1.5}}}
    a, b = from_mapping(spec), from_mapping(spec)
    pd.testing.assert_frame_equal(a.points, b.points)
    assert len(a.points) == 50
    assert a.points["kp_joint1"].between(1.0, 10.0).all() and a.points["mismatch"].between(0.5, 1.5).all()
    if method == "lhs":  # one sample in each of the 50 strata
        strata = np.floor((a.points["kp_joint1"] - 1.0) / 9.0 * 50).astype(int)
        assert sorted(strata) == list(range(50))


@pytest.mark.parametrize("spec, needle", [
    ({"base": "paper-fig7", "parameters": {"kp": {"values": [1.0]}}, "bogus": 1}, "unknown key 'bogus'"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 5.0, "max": 1.0, "count": 3}}}, "empty range"),
    ({"base": "paper-fig7", "parameters": {"kp": {"values": [-1.0, 2.0]}}}, "negative gains"),
    ({"base": "paper-fig7", "parameters": {"kp_nope": {"values": [1.0]}}}, "unknown parameter 'kp_nope'"),
    ({"base": "paper-fig99", "parameters": {"kp": {"values": [1.0]}}}, "base: .*no such scenario"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 1.0, "max": 2.0}}}, "needs count >= 1 on a grid"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 1.0, "max": 2.0, "step": 1}}}, "unknown key 'step'"),
    ({"base": "paper-fig7", "method": "lhs", "parameters": {"kp": {"min": 1.0, "max": 2.0}}}, "needs samples"),
    ({"base": "paper-fig6", "parameters": {"ki": {"values": [1.0]}}}, "no integral action"),
    ({"base": "paper-fig7", "parameters": {}}, "at least one parameter"),
])
def test_bad_studies_are_rejected(spec, needle):
    with pytest.raises(StudyError, match=needle):
        from_mapping(spec)


def test_unreachable_scheduler_is_a_quick_error(tiny, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(StudyError, match="cannot reach the Dask scheduler"):
        run_study(load_study(tiny), tmp_path / "x.parquet", scheduler=f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - start < 20  # [s]: bounded, not a hang
    assert not (tmp_path / "x.parquet").exists()


def test_rerun_skips_finished_points_and_another_study_is_refused(tiny, tmp_path, reference_table):
    out = tmp_path / "reference.parquet"
    before = out.stat().st_mtime_ns
    again = run_study(load_study(tiny), out)
    _same(again, reference_table)
    assert out.stat().st_mtime_ns == before  # nothing was left to run or write
    other = tmp_path / "other.toml"
    other.write_text(TINY.format(duration=2.0))
    with pytest.raises(StudyError, match="holds the results of another study"):
        run_study(load_study(other), out)


def test_sigkill_loses_at_most_the_chunks_in_flight(tiny, tmp_path, reference_table):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(duration=1.0))
    out = tmp_path / "killed.parquet"
    proc = subprocess.Popen([sys.executable, "-m", "lapgrasp.cli", "sweep", str(path), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not out.exists():
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = pq.read_table(out).to_pandas()  # readable, never half-written
    assert 0 < len(partial) < 40 and len(partial) % 2 == 0
    finished = run_study(load_study(tiny), out)
    _same(finished, reference_table)


def test_local_processes_give_the_same_table(tiny, tmp_path, reference_table):
    _same(run_study(load_study(tiny), tmp_path / "proc.parquet", workers=2), reference_table)


def test_dask_local_cluster_gives_the_same_table_even_when_a_worker_dies(tiny, tmp_path, reference_table):
    from distributed import LocalCluster

    _same(run_study(load_study(tiny), tmp_path / "dask.parquet", dask_local=2), reference_table)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        killed = []

        def kill_a_worker(chunks_done: int) -> None:
            if chunks_done == 2 and not killed:
                nanny = next(iter(cluster.workers.values()))
                os.kill(nanny.process.process.pid, signal.SIGKILL)
                killed.append(True)

        table = run_study(load_study(tiny), tmp_path / "killed-worker.parquet",
                          scheduler=cluster.scheduler_address, on_chunk=kill_a_worker)
    assert killed
    _same(table, reference_table)


def test_sweep_and_report_cli(tiny, tmp_path, capsys):
    out = tmp_path / "t.parquet"
    assert main(["sweep", str(tiny), "--out", str(out), "--quiet"]) == 0
    assert "40 of 40 points (40 ok)" in capsys.readouterr().out
    report = tmp_path / "report"
    assert main(["report", str(out), "--out", str(report)]) == 0
    text = (report / "report.md").read_text()
    assert "| paper Fig. 7 |" in text and "| paper Fig. 8 |" in text and "best found" in text
    for name in ("heatmaps.png", "pareto.png", "disturbance.png"):
        assert (report / name).stat().st_size > 10_000
    assert main(["sweep", str(tiny), "--out", str(out), "--workers", "0"]) == 2
    assert "workers must be >= 1" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none.parquet"), "--out", str(report)]) == 2


def test_pareto_front_is_the_non_dominated_set():
    rng = np.random.default_rng(0)
    energy, rtime = rng.random(300), rng.random(300)
    rtime[::17] = np.inf
    front = pareto_front(energy, rtime)
    for i in range(300):
        dominated = np.any((energy < energy[i]) & (rtime <= rtime[i]) | (energy <= energy[i]) & (rtime < rtime[i]))
        assert front[i] == (np.isfinite(rtime[i]) and not dominated)


def test_shipped_study_loads():
    study = load_study("section5-gains")
    assert len(study.points) == 7 * 7 * 2 * 4


def test_a_huge_grid_is_refused_before_it_is_laid_out():
    spec = {"base": "paper-fig7", "parameters": {"kp": {"min": 1.0, "max": 2.0, "count": 20_000},
                                                  "ki": {"min": 0.1, "max": 1.0, "count": 1_000}}}
    start = time.monotonic()
    with pytest.raises(StudyError, match=re.escape(
            "the study has 20,000,000 points (20,000 kp x 1,000 ki), above the limit of 200,000 (its tables would "
            "take about 11 GB of memory); shrink it, or raise the limit with max_points=")):
        from_mapping(spec)
    assert time.monotonic() - start < 0.5  # [s]: counted from the axes, not allocated
    assert MAX_POINTS == 200_000


def test_the_point_limit_can_be_raised_and_holds_in_the_workers(tmp_path):
    grid = {"base": "paper-fig7", "duration": 0.2, "parameters": {"kp": {"min": 1.0, "max": 2.0, "count": 300}}}
    with pytest.raises(StudyError, match=r"has 300 points \(300 kp\), above the limit of 100 "):
        from_mapping(grid, max_points=100)
    assert len(from_mapping(grid, max_points=300).points) == 300
    with pytest.raises(StudyError, match="chunk_size must be an integer from 1 to the point limit, 300, got 301"):
        from_mapping({**grid, "chunk_size": 301}, max_points=300)
    path = tmp_path / "grid.toml"
    path.write_text('base = "paper-fig7"\n[parameters]\nkp = { min = 1.0, max = 2.0, count = 300 }\n')
    with pytest.raises(StudyError, match="above the limit of 299"):
        load_study(path, max_points=299)
    assert load_study(path, max_points=300).max_points == 300
    with pytest.raises(StudyError, match="above the limit of 100"):  # a worker rebuilds it with the sweep's limit
        run_chunk(grid, [0], max_points=100)
    assert run_chunk(grid, [0], max_points=300)[0]["status"] == "ok"


BIG = "1" + "0" * 400  # 10**400, an integer TOML reads whole
PARAMS = '[parameters]\nkp = { values = [2.0, 4.0] }\n'


@pytest.mark.parametrize("content, needle", [
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)), "not UTF-8 text"),
    ('name = "caf\xe9"'.encode("latin-1"), r"not UTF-8 text \(byte 11\)"),
    (b"\x00\x01 = = =", "not valid TOML"),
    ("x = " + "[" * 50_000 + "]" * 50_000, "nested too deeply"),
    ("x = " + "{a = " * 5_000 + "1" + "}" * 5_000, "nested too deeply"),
    ('base = ["paper-fig7"]\n' + PARAMS, r"base must be a scenario name or file, got \['paper-fig7'\]"),
    ('base = "paper-fig7"\nintegrator = ["euler"]\n' + PARAMS, "integrator must be a string"),
    ('name = 3\nbase = "paper-fig7"\n' + PARAMS, "name must be a string, got 3"),
    ('base = "paper-fig7"\nmethod = "random"\nsamples = ' + BIG + "\n" + PARAMS, "has 10\\^400 points"),
    ('base = "paper-fig7"\n[parameters]\nkp = { min = 1.0, max = 2.0, count = ' + BIG + " }\n",
     r"has 10\^400 points \(10\^400 kp\)"),
    ('base = "paper-fig7"\n[parameters]\nkp = { values = [' + BIG + "] }\n",
     r"kp.values\[0\] must be a finite number, got an integer of about 10\^400"),
    ('base = "paper-fig7"\nseed = ' + BIG + "\n" + PARAMS,
     r"seed must be an integer from 0 to 2\*\*63 - 1, got an integer of about 10\^400"),
    ('base = "paper-fig7"\nseed = -1\n' + PARAMS, r"seed must be an integer from 0 to 2\*\*63 - 1, got -1"),
    ('base = "paper-fig7"\nseed = true\n' + PARAMS, r"seed must be an integer from 0 to 2\*\*63 - 1, got True"),
    ('base = "paper-fig7"\nchunk_size = ' + BIG + "\n" + PARAMS,
     "chunk_size must be an integer from 1 to the point limit, 200,000"),
    ('base = "paper-fig7"\nduration = ' + BIG + "\n" + PARAMS, "duration must be a finite number"),
    ('base = "paper-fig7"\nparameters = "kp"\n', r"\[parameters\] must be a table of parameters to vary, got 'kp'"),
    ('base = "paper-fig7"\n[parameters]\nkp = "fast"\n', r"\[parameters.kp\] must be a table, got str"),
    ('base = "paper-fig7"\n[parameters]\nkp = { values = "2.0" }\n', r"kp.values must be a non-empty list"),
    ("# " + "x" * (1 << 20), "too large for a study file"),
])
def test_a_bad_study_file_is_one_line_never_a_traceback(content, needle, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(StudyError, match=needle) as info:
        load_study(path)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400

