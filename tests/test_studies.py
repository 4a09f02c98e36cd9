"""Gain studies: layout, executors, resumption after SIGKILL, Dask, reports."""

from __future__ import annotations

import concurrent.futures
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import lapgrasp
import lapgrasp.studies as studies
from lapgrasp.cli import main
from lapgrasp.description import render_xacro
from lapgrasp.experiments.report import pareto_front, write_report
from lapgrasp.studies import (
    MAX_POINTS,
    StudyError,
    from_mapping,
    load_study,
    lock_path,
    parts_dir,
    run_chunk,
    run_study,
    worker_count,
)

REPO = Path(__file__).resolve().parents[1]
SECTION5_XACRO = REPO / "urdf" / "section5_two_link.urdf.xacro"
FIG7 = (Path(lapgrasp.__file__).resolve().parent / "scenarios" / "paper-fig7.toml").read_text()
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))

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


SMALL = """name = "small"
base = "{base}"
method = "grid"
chunk_size = {chunk}
duration = 0.2
integrator = "euler"

[parameters]
kp = {{ values = {kp} }}
"""


def _small(tmp_path: Path, base: str | Path = "paper-fig7", kp=(2.0, 4.0), chunk: int = 1) -> Path:
    """A study of a few points of 0.2 s: milliseconds each."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(base=base, kp=list(kp), chunk=chunk))
    return path


def _scenario(tmp_path: Path, name: str = "my-base", source: str | Path = "section5_two_link",
              value: str = "[1.0, 0.5]", args: str = "") -> Path:
    """paper-fig7 as a file of its own, with another name, robot source or disturbance."""
    text = FIG7.replace('name = "paper-fig7"', f'name = "{name}"')
    text = text.replace('source = "section5_two_link"', f'source = "{source}"' + (f"\nargs = {args}" if args else ""))
    text = text.replace("value = [1.0, 0.5]", f"value = {value}")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _stop_after(chunks: int):
    """An on_chunk that interrupts the sweep after ``chunks`` chunks, as Ctrl-C would."""
    def on_chunk(done: int) -> None:
        if done == chunks:
            raise KeyboardInterrupt
    return on_chunk


def _chunk_files(out: Path) -> list[Path]:
    return sorted(parts_dir(out).glob("chunk-*.parquet"))


def _wait_for_a_chunk(proc: subprocess.Popen, out: Path, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not _chunk_files(out) and proc.poll() is None:
        time.sleep(0.01)
    assert _chunk_files(out), "the sweep wrote no chunk"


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
            "parameters": {"kp": {"min": 1.0, "max": 10.0}, "model_scale": {"min": 0.5, "max": 1.5}}}
    a, b = from_mapping(spec), from_mapping(spec)
    pd.testing.assert_frame_equal(a.points, b.points)
    assert len(a.points) == 50
    assert a.points["kp_joint1"].between(1.0, 10.0).all() and a.points["model_scale"].between(0.5, 1.5).all()
    if method == "lhs":  # one sample in each of the 50 strata
        strata = np.floor((a.points["kp_joint1"] - 1.0) / 9.0 * 50).astype(int)
        assert sorted(strata) == list(range(50))


@pytest.mark.parametrize("spec, needle", [
    ({"base": "paper-fig7", "parameters": {"kp": {"values": [1.0]}}, "bogus": 1}, "unknown key 'bogus'"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 5.0, "max": 1.0, "count": 3}}}, "empty range"),
    ({"base": "paper-fig7", "parameters": {"kp": {"values": [-1.0, 2.0]}}},
     r"\[parameters\] kp = -1: kp must be > 0 for every joint, got \[-1\. -1\.\]"),  # the law's own words
    ({"base": "paper-fig7", "parameters": {"kp_joint2": {"values": [2.0, -1.0]}}},
     r"\[parameters\] kp_joint2 = -1: kp must be > 0 for every joint, got \[ 2\.4 -1\. \]"),
    ({"base": "paper-fig7", "parameters": {"model_scale": {"values": [0.0, 1.0]}}}, "model_scale must be > 0"),
    ({"base": "paper-fig7", "parameters": {"kp_nope": {"values": [1.0]}}}, "unknown parameter 'kp_nope'"),
    ({"base": "paper-fig99", "parameters": {"kp": {"values": [1.0]}}}, "base: .*no such scenario"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 1.0, "max": 2.0}}}, "needs count >= 1 on a grid"),
    ({"base": "paper-fig7", "parameters": {"kp": {"min": 1.0, "max": 2.0, "step": 1}}}, "unknown key 'step'"),
    ({"base": "paper-fig7", "method": "lhs", "parameters": {"kp": {"min": 1.0, "max": 2.0}}}, "needs samples"),
    ({"base": "paper-fig6", "parameters": {"ki": {"values": [1.0]}}},
     "unknown parameter 'ki' for the base's 'computed-torque'; allowed: kp, kd, tracking_time, model_scale, "),
    ({"base": "paper-fig7", "parameters": {"observer_gain": {"values": [1.0]}}},
     "unknown parameter 'observer_gain' for the base's 'computed-torque-integral'"),
    ({"base": "paper-fig7", "parameters": {"mismatch": {"values": [1.0]}}}, "unknown parameter 'mismatch'"),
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
    assert time.monotonic() - start < 10  # [s]: bounded, not a hang
    assert not list(tmp_path.glob("x.parquet*"))  # nothing written, not even the lock


def test_rerun_skips_finished_points_and_another_study_is_refused(tiny, tmp_path, reference_table):
    out = tmp_path / "reference.parquet"
    before = out.stat().st_mtime_ns
    again = run_study(load_study(tiny), out)
    _same(again, reference_table)
    assert out.stat().st_mtime_ns == before  # nothing was left to run or write
    other = tmp_path / "other.toml"
    other.write_text(TINY.format(duration=2.0))  # the study's duration is the base scenario's too
    with pytest.raises(StudyError, match=re.escape(
            f"{out}: the study spec and the base scenario 'paper-fig7' changed since this table was started "
            "(robot description, lapgrasp version unchanged); choose another `out` or delete it to start again")):
        run_study(load_study(other), out)
    assert out.stat().st_mtime_ns == before


def test_sigkill_keeps_every_finished_chunk_and_the_rerun_ends_with_the_same_table(tiny, tmp_path,
                                                                                   reference_table):
    out = tmp_path / "killed.parquet"
    proc = subprocess.Popen([sys.executable, "-m", "lapgrasp.cli", "sweep", str(tiny), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    _wait_for_a_chunk(proc, out)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists()  # the table is written once, at the end
    chunks = [pq.read_table(path).to_pandas() for path in _chunk_files(out)]  # each readable, never half-written
    assert chunks and all(len(chunk) == 2 for chunk in chunks)  # whole chunks of chunk_size = 2
    assert 0 < sum(map(len, chunks)) < 40
    # what a kill in the middle of a chunk's write leaves: a temporary file, never read
    half = parts_dir(out) / ".chunk-00000000.parquet.abc123.tmp.parquet"
    half.write_bytes(b"PAR1 half a chunk")
    finished = run_study(load_study(tiny), out, threads=1)
    _same(finished, reference_table)
    _same(pq.read_table(out).to_pandas(), reference_table)
    assert not parts_dir(out).exists() and not half.exists()


def test_each_chunk_is_a_file_of_its_own_and_the_table_is_written_once(tmp_path):
    study = load_study(_small(tmp_path, kp=[1.0, 2.0, 3.0, 4.0, 5.0], chunk=2))
    out = tmp_path / "s.parquet"
    seen = []

    def look(done: int) -> None:
        files = _chunk_files(out)
        seen.append((done, len(files), out.exists(), pq.read_metadata(files[-1]).num_rows))

    table = run_study(study, out, on_chunk=look)
    # a chunk's write is of its own rows: its cost does not grow with the study
    assert sorted(seen) == [(1, 1, False, 2), (2, 2, False, 2), (3, 3, False, 1)]
    assert [p.name for p in sorted(parts_dir(out).parent.iterdir())] == ["s.parquet", "s.parquet.lock", "small.toml"]
    pd.testing.assert_frame_equal(pq.read_table(out).to_pandas(), table)
    assert table["point"].tolist() == [0, 1, 2, 3, 4]


def test_a_kill_after_the_table_is_written_but_before_the_parts_are_removed_is_harmless(tmp_path, monkeypatch):
    study = load_study(_small(tmp_path))
    out = tmp_path / "s.parquet"
    monkeypatch.setattr(studies.store.shutil, "rmtree", lambda *args, **kwargs: None)
    first = run_study(study, out)
    monkeypatch.undo()
    assert len(_chunk_files(out)) == 2 and out.exists()
    before = out.stat().st_mtime_ns
    again = run_study(load_study(_small(tmp_path)), out)
    pd.testing.assert_frame_equal(again, first)
    assert out.stat().st_mtime_ns == before and not parts_dir(out).exists()


def test_a_failing_point_is_recorded_and_the_others_still_run(tmp_path, monkeypatch):
    run_rows = studies.run_rows

    def fails_at_point_1(study, rows, threads):
        if 1 in rows["point"].tolist():
            raise RuntimeError("no luck at point 1\nand a second line")
        return run_rows(study, rows, threads)

    monkeypatch.setattr(studies.executors, "run_rows", fails_at_point_1)
    table = run_study(load_study(_small(tmp_path, kp=[1.0, 2.0, 3.0], chunk=3)), tmp_path / "s.parquet")
    assert table["status"].tolist() == ["ok", "failed", "ok"]
    assert table.loc[1, "reason"] == "RuntimeError: no luck at point 1"
    assert np.isnan(table.loc[1, "rms_error"]) and table.loc[0, "rms_error"] > 0
    assert table["point"].tolist() == [0, 1, 2]


def test_the_key_covers_the_base_scenario_as_resolved(tmp_path):
    study_file = _small(tmp_path, base=_scenario(tmp_path))
    study = load_study(study_file)
    out = tmp_path / "s.parquet"
    run_study(study, out)
    meta = pq.read_schema(out).metadata
    assert meta[b"lapgrasp_study_key"].decode() == study.key
    parts = json.loads(meta[b"lapgrasp_key_parts"])
    assert parts == study.key_parts and set(parts) == {"study spec", "base scenario", "robot description",
                                                       "lapgrasp version"}
    _scenario(tmp_path, value="[2.0, 0.5]")  # the same study file, another base disturbance
    with pytest.raises(StudyError, match=re.escape(
            f"{out}: the base scenario 'my-base' changed since this table was started (study spec, robot "
            "description, lapgrasp version unchanged); choose another `out` or delete it to start again")):
        run_study(load_study(study_file), out)
    _scenario(tmp_path)  # put back: the table is its own again
    assert run_study(load_study(study_file), out)["point"].tolist() == [0, 1]


def test_the_key_covers_the_robot_description_and_its_xacro_arguments(tmp_path):
    urdf = tmp_path / "two_link.urdf"
    urdf.write_text(render_xacro(SECTION5_XACRO))
    study_file = _small(tmp_path, base=_scenario(tmp_path, source=urdf))
    out = tmp_path / "s.parquet"
    run_study(load_study(study_file), out)
    urdf.write_text(urdf.read_text().replace("<robot", "<!-- edited -->\n<robot", 1))  # same model, other bytes
    with pytest.raises(StudyError, match=re.escape(
            "the robot description changed since this table was started (study spec, base scenario, lapgrasp "
            "version unchanged)")):
        run_study(load_study(study_file), out)
    # xacro: the rendered URDF's bytes and the arguments; the same bytes under other arguments count too
    plain = load_study(_small(tmp_path, base=_scenario(tmp_path, name="plain")))
    argued = load_study(_small(tmp_path, base=_scenario(tmp_path, name="argued", args='{ m1 = "1.0" }')))
    descriptions = [s.base.build()[0].description for s in (plain, argued)]
    assert descriptions[0].urdf_path.read_bytes() == descriptions[1].urdf_path.read_bytes()
    assert plain.key_parts["robot description"] != argued.key_parts["robot description"]


def test_the_key_covers_lapgrasp_version_and_unfinished_chunks_are_checked_too(tmp_path, monkeypatch):
    study_file = _small(tmp_path, kp=[1.0, 2.0, 3.0])
    out = tmp_path / "s.parquet"
    with pytest.raises(KeyboardInterrupt):
        run_study(load_study(study_file), out, on_chunk=_stop_after(1))
    assert len(_chunk_files(out)) == 1 and not out.exists()
    old = lapgrasp.__version__
    monkeypatch.setattr(lapgrasp._version, "__version__", "9.9.9")
    with pytest.raises(StudyError, match=re.escape(
            f"{out}: the lapgrasp version ({old} then, 9.9.9 now) changed since this table was started (study "
            f"spec, base scenario, robot description unchanged); choose another `out` or delete it and "
            f"{parts_dir(out)} to start again")):
        run_study(load_study(study_file), out)
    monkeypatch.undo()
    unfinished = f"{out} is unfinished: its finished chunks are in {parts_dir(out)}; rerun the same `lapgrasp sweep"
    with pytest.raises(StudyError, match=re.escape(unfinished)):
        write_report(out, tmp_path / "report")
    assert run_study(load_study(study_file), out)["point"].tolist() == [0, 1, 2]


def test_rows_that_are_not_points_of_the_study_are_refused(tmp_path):
    study_file = _small(tmp_path, kp=[1.0, 2.0, 3.0, 4.0])
    out = tmp_path / "s.parquet"
    run_study(load_study(study_file), out)
    table = pq.read_table(out)
    frame = table.to_pandas()

    def rewrite(rows: pd.DataFrame, path: Path = out) -> None:
        pq.write_table(pa.Table.from_pandas(rows, schema=table.schema, preserve_index=False), path)

    changed = frame.copy()
    changed.loc[1, "kp_joint1"] = 99.0
    rewrite(pd.concat([changed, frame.iloc[[0]].assign(point=7)]))
    with pytest.raises(StudyError, match=re.escape(
            f"{out}: 2 rows are not points of this study: 1 with point ids the study does not have (7); "
            "1 whose parameters differ from the study's points (1); choose another `out` or delete it")):
        run_study(load_study(study_file), out)
    rewrite(pd.concat([frame, frame.iloc[[2, 3]]]))
    with pytest.raises(StudyError, match=re.escape("2 point ids appear more than once (2, 3)")):
        run_study(load_study(study_file), out)
    rewrite(frame)
    parts_dir(out).mkdir()  # a chunk that repeats a point of the table with other numbers
    rewrite(frame.iloc[[0]].assign(run_time=1.0), parts_dir(out) / "chunk-00000000.parquet")
    with pytest.raises(StudyError, match=re.escape(
            f"1 point ids appear more than once (0); choose another `out` or delete it and {parts_dir(out)}")):
        run_study(load_study(study_file), out)


def test_a_second_writer_is_refused_at_once(tmp_path):
    study_file = _small(tmp_path)
    out = tmp_path / "s.parquet"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from filelock import FileLock; lock = FileLock(sys.argv[1]); "
         "lock.acquire(); print('held', flush=True); time.sleep(60)", str(lock_path(out))],
        stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "held"
        start = time.monotonic()
        with pytest.raises(StudyError, match=re.escape(
                f"{out} is being written by another sweep (lock {lock_path(out)}); wait for it or choose another "
                "`out`")):
            run_study(load_study(study_file), out)
        assert time.monotonic() - start < 2.0  # [s]: at once, not after waiting
        assert not out.exists() and not parts_dir(out).exists()
    finally:
        holder.kill()  # the kernel drops a dead process's lock: no stale lock to clear by hand
        holder.wait()
    refused = []

    def second_sweep(done: int) -> None:  # a concurrent writer in this process, while the first writes
        if done == 1:
            with pytest.raises(StudyError, match="is being written by another sweep"):
                run_study(load_study(study_file), out)
            refused.append(done)

    assert run_study(load_study(study_file), out, on_chunk=second_sweep)["point"].tolist() == [0, 1]
    assert refused == [1]


@pytest.mark.parametrize("executor", [["--workers", "2"], ["--dask-local", "2"]])
def test_ctrl_c_stops_the_sweep_within_seconds_and_keeps_the_finished_chunks(executor, tmp_path, reference_table):
    path = tmp_path / "ones.toml"  # the tiny study a point per chunk: 40 chunks, the same numbers
    path.write_text(TINY.format(duration=1.0).replace("chunk_size = 2", "chunk_size = 1"))
    out = tmp_path / "interrupted.parquet"
    with open(tmp_path / "stderr.txt", "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "lapgrasp.cli", "sweep", str(path), "--out", str(out),
                                 "--quiet", *executor], stdout=subprocess.DEVNULL, stderr=err, env=ENV)
        _wait_for_a_chunk(proc, out)  # waits on state: a chunk on disk, so the workers are running
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=120)  # a bound for a loaded machine, not a speed claim: that is make bench's
    assert code == 130, (tmp_path / "stderr.txt").read_text()
    assert "lapgrasp sweep: interrupted" in (tmp_path / "stderr.txt").read_text()
    assert not out.exists()
    done = sum(len(pq.read_table(p)) for p in _chunk_files(out))  # every finished chunk is on disk, readable
    assert 0 < done < 40
    _same(run_study(load_study(path), out, threads=1), reference_table)  # the resume completes, same numbers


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
        worker = next(iter(cluster.scheduler_info["workers"]))
        with pytest.raises(StudyError, match=f"{worker} answered, but as 'Worker', not as a Dask scheduler"):
            run_study(load_study(tiny), tmp_path / "worker.parquet", scheduler=worker)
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


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    return load_study(_small(tmp_path_factory.mktemp("small")))


@pytest.mark.parametrize("address", ["localhost:8786", "tcp://", "tcp://host", "tcp://host:0", "tcp://host:65536",
                                     "http://host:8786", "tcp://host:8786/path", " tcp://host:8786", "", 8786])
def test_a_malformed_scheduler_address_is_refused(address, small_study, tmp_path):
    with pytest.raises(StudyError, match=r"is not a Dask scheduler address; give tcp://HOST:PORT"):
        run_study(small_study, tmp_path / "x.parquet", scheduler=address)
    assert not list(tmp_path.iterdir())


@contextmanager
def _server(reply: bytes | None):
    """A TCP server on 127.0.0.1 that accepts, then says ``reply`` (or nothing); stopped on exit."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.1)
    stop, conns = threading.Event(), []

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:  # socket.timeout is TimeoutError from 3.10 on
                continue
            conns.append(conn)
            if reply is not None:
                try:
                    conn.sendall(reply)
                except OSError:
                    pass

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        stop.set()
        thread.join(5)
        for conn in conns:
            conn.close()
        server.close()


@pytest.mark.parametrize("reply, needle", [
    (None, "accepted the connection but did not answer as a Dask scheduler within"),
    (b"HTTP/1.1 200 OK\r\n\r\n" + bytes(range(256)) * 16, "answered with bytes that are not a Dask message"),
])
def test_a_port_that_is_not_a_dask_scheduler_is_refused_within_10_s(reply, needle, small_study, tmp_path):
    with _server(reply) as port:
        start = time.monotonic()
        with pytest.raises(StudyError, match=f"tcp://127.0.0.1:{port} {needle}") as info:
            run_study(small_study, tmp_path / "x.parquet", scheduler=f"tcp://127.0.0.1:{port}")
        assert time.monotonic() - start < 10.0  # [s]; measured 5.8 s silent, 0.01 s garbage
    assert "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())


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


def test_workers_are_capped_at_the_chunks_and_the_cpus(tmp_path, monkeypatch):
    started = []

    class Recording(concurrent.futures.ProcessPoolExecutor):
        def __init__(self, max_workers=None, **kwargs):
            started.append(max_workers)
            super().__init__(max_workers, **kwargs)

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", Recording)
    monkeypatch.setattr(studies.executors, "_cpus", lambda: 64)
    study = from_mapping({"base": "paper-fig7", "chunk_size": 2, "duration": 0.2, "integrator": "euler",
                          "parameters": {"kp": {"values": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]}}})  # 3 chunks, no name
    assert len(run_study(study, tmp_path / "s.parquet", workers=64)) == 6
    assert started == [3]
    monkeypatch.setattr(studies.executors, "_cpus", lambda: 2)
    assert worker_count(64, 3) == 2 and worker_count(1, 3) == 1 and worker_count(4, 0) == 1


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


def test_report_of_a_study_where_no_point_succeeded(tmp_path):
    study = from_mapping({"name": "too-stiff", "base": "paper-fig7", "duration": 0.5, "integrator": "euler",
                          "parameters": {"kp": {"values": [1e9, 2e9]}, "kd": {"values": [1e5]}}})
    out = tmp_path / "s.parquet"
    assert run_study(study, out)["status"].tolist() == ["diverged", "diverged"]
    written = write_report(out, tmp_path / "report")
    assert written == [tmp_path / "report" / "report.md"]  # no heatmaps of nothing
    text = written[0].read_text()
    assert "# Study too-stiff: 2 points (0 ok, 2 diverged, 0 failed)" in text
    assert "No point succeeded" in text and "| diverged | non-finite state at t = N s | 2 |" in text


def test_report_of_a_study_of_a_law_without_integral_action(tmp_path):
    """A PD base has no k_i column (its law varies kp, kd, ...): its report shows k_i = 0, and runs the paper's gains
    as PD."""
    study = from_mapping({"name": "pd", "base": "paper-fig6", "duration": 0.5, "integrator": "euler",
                          "parameters": {"kp": {"values": [2.0, 4.2]}}})
    assert not any(c.startswith("ki") for c in study.points.columns)
    out = tmp_path / "s.parquet"
    assert run_study(study, out)["status"].tolist() == ["ok", "ok"]
    written = write_report(out, tmp_path / "report")
    assert {p.name for p in written} == {"heatmaps.png", "pareto.png", "disturbance.png", "report.md"}
    text = (tmp_path / "report" / "report.md").read_text()
    assert "| paper Fig. 7 | 2.4 | 4.2 | 0 |" in text and "| paper Fig. 8 | 12 | 21 | 0 |" in text


def _study_table(tmp_path: Path, rows: pd.DataFrame, meta: dict[bytes, bytes]) -> Path:
    path = tmp_path / "t.parquet"
    table = pa.Table.from_pandas(rows, preserve_index=False)
    pq.write_table(table.replace_schema_metadata({**(table.schema.metadata or {}), **meta}), path)
    return path


def _not_parquet(folder: Path) -> Path:
    path = folder / "t.parquet"
    path.write_bytes(b"PAR1 not a table")
    return path


@pytest.mark.parametrize("make, needle", [
    (_not_parquet, "not a lapgrasp study table: not a readable Parquet file"),
    (lambda d: _study_table(d, pd.DataFrame({"a": [1.0]}), {}), r"not a lapgrasp study table \(no study in its"),
    (lambda d: _study_table(d, pd.DataFrame({"a": [1.0]}), {b"lapgrasp_study": b"{not json"}),
     "its study metadata is not JSON"),
    (lambda d: _study_table(d, pd.DataFrame({"a": [1.0]}), {b"lapgrasp_study": b"[1, 2]"}),
     "its study metadata is not a table of keys"),
    (lambda d: _study_table(d, pd.DataFrame({"point": [0]}), {b"lapgrasp_study": json.dumps(
        {"base": "paper-fig7", "parameters": {"kp": {"values": [1.0]}}}).encode()}),
     "not a lapgrasp study table of 'study': it lacks the columns kp_joint1"),
])
def test_report_of_a_table_that_is_not_a_study_table_is_one_line(make, needle, tmp_path):
    path = make(tmp_path)
    with pytest.raises(StudyError, match=needle) as info:
        write_report(path, tmp_path / "report")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "report").exists()


def test_a_study_of_the_observer_under_a_tool_force_equals_simulate_point_by_point(tmp_path):
    """The base grasper-observer (momentum observer, tremor force at the tip through J^T, 1 kHz sampled control,
    saturation) runs in a sweep, and every row equals lapgrasp.simulate of that point."""
    from lapgrasp.studies import from_mapping, run_study

    spec = {"name": "observer-study", "base": "grasper-observer", "duration": 0.2, "method": "grid",
            "parameters": {"observer_gain": {"values": [300.0, 1000.0]}, "kp": {"values": [4e3, 1e4]},
                           "effort_scale": {"values": [1.0, 0.02]}, "disturbance_scale": {"values": [1.0, 3.0]}}}
    study = from_mapping(spec)
    table = run_study(study, tmp_path / "s.parquet")
    assert len(table) == 16 and set(table["status"]) == {"ok"}
    base = study.base
    for row in table.to_dict("records"):
        robot, controller, reference, disturbance, kwargs = base.build()
        plant = robot.with_model(robot.model.copy())
        plant.model.effortLimit[:] = robot.effort_limit * row["effort_scale"]
        gains = lapgrasp.Gains.of(2, kp=[row["kp_wrist_pitch"], row["kp_wrist_yaw"]],
                                  kd=[row["kd_wrist_pitch"], row["kd_wrist_yaw"]])
        ko = [row["observer_gain_wrist_pitch"], row["observer_gain_wrist_yaw"]]
        single_controller = lapgrasp.ComputedTorqueObserver(plant, gains, saturate=True, observer_gain=ko)
        single = lapgrasp.simulate(plant, single_controller, reference, _scaled(disturbance, row["disturbance_scale"]),
                                   **kwargs)
        m = single.metrics(band=study.band)
        for key in ("rms_error", "max_error", "control_energy", "feedback_energy", "peak_torque",
                    "saturated_fraction", "rejection_time"):
            assert row[key] == pytest.approx(m[key], rel=1e-9, abs=1e-12), (key, row["point"])
    assert table["saturated_fraction"].max() > 0  # the 2 % limits saturate: the option is exercised


def _scaled(disturbance, factor: float):
    """The disturbance times ``factor``, as the study's disturbance_scale applies it."""
    import copy

    scaled = copy.copy(disturbance)
    forces = disturbance.forces
    object.__setattr__(scaled, "forces", lambda t: factor * forces(t))
    return scaled



def test_library_messages_name_the_library_argument(tmp_path):
    study_file = _small(tmp_path)
    folder = tmp_path / "a-folder.parquet"  # a folder named as a table
    folder.mkdir()
    with pytest.raises(StudyError, match=re.escape(f"`out` {folder} is a folder; give the path of the table")):
        run_study(load_study(study_file), folder)
