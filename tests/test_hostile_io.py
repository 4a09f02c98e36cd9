"""Hostile neighbours and hostile files: a local Dask cluster others cannot use, writes that are all or nothing
under a real file-size limit, and run files and tables sized before they are read."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import lapgrasp
from lapgrasp import limits
from lapgrasp._io import atomic_write_text, write_together
from lapgrasp.cli import main
from lapgrasp.exceptions import LimitExceeded, OutputError
from lapgrasp.identification import Identification
from lapgrasp.results import SimulationResult
from lapgrasp.studies import StudyError, load_study, run_study

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
FIG7 = (Path(lapgrasp.__file__).resolve().parent / "scenarios" / "paper-fig7.toml").read_text()

TINY = """name = "tiny"
base = "paper-fig7"
method = "grid"
chunk_size = 2
duration = 0.5
integrator = "euler"
band = 0.05

[parameters]
kp = { min = 2.0, max = 20.0, count = 4, log = true }
ki = { min = 0.5, max = 8.0, count = 2, log = true }
"""


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    a, b = (x.drop(columns="run_time").sort_values("point").reset_index(drop=True) for x in (a, b))
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


# -- A. a local Dask cluster that only the sweep can use -------------------------------------------

#: Another local process: it connects with a plain Client (as the report's attacker did), over plain TCP, and
#: with a certificate of its own, and tries to run code on the scheduler and on a worker; and it speaks Dask's
#: protocol to a worker's own port, over TCP. Prints what happened.
ATTACKER = textwrap.dedent("""
    import asyncio, json, sys
    from distributed import Client
    from distributed.comm import connect
    from distributed.security import Security

    address, marker, worker = sys.argv[1], sys.argv[2], sys.argv[3]

    def touch(path=marker):
        with open(path, "a") as f:
            f.write("ran\\n")
        return "ran"

    outcome = {}
    for label, addr, kw in [("plain", address, {}), ("tcp", address.replace("tls://", "tcp://"), {}),
                            ("own-certificate", address, {"security": Security.temporary()})]:
        try:
            client = Client(addr, timeout=5, **kw)
        except Exception as e:
            outcome[label] = "refused: " + type(e).__name__
            continue
        try:
            client.run_on_scheduler(touch)
            client.submit(touch, pure=False).result(timeout=10)
            outcome[label] = "ran"
        except Exception as e:
            outcome[label] = "failed: " + type(e).__name__
        finally:
            client.close()

    async def ask_the_worker():
        comm = await connect(worker.replace("tls://", "tcp://"), timeout=5)
        try:
            await comm.write({"op": "identity", "reply": True})
            return (await asyncio.wait_for(comm.read(), 5))["type"]
        finally:
            comm.abort()

    try:
        outcome["worker-tcp"] = "answered as " + asyncio.run(ask_the_worker())
    except Exception as e:
        outcome["worker-tcp"] = "refused: " + type(e).__name__
    print(json.dumps(outcome))
""")


def _attack(address: str, marker: Path, worker: str) -> dict[str, str]:
    proc = subprocess.run([sys.executable, "-c", ATTACKER, address, str(marker), worker], capture_output=True,
                          text=True, timeout=90, env=ENV)  # 4 tries of at most 5-10 s each, plus imports
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_attacker_runs_code_on_an_open_local_cluster(tmp_path):
    """The control: the same attack on a LocalCluster as lapgrasp started it before (TCP, no TLS) works."""
    from distributed import LocalCluster

    marker = tmp_path / "ran.txt"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tcp://",
                      dashboard_address=None) as cluster:
        outcome = _attack(cluster.scheduler_address, marker, next(iter(cluster.scheduler_info["workers"])))
    assert outcome["plain"] == "ran" and outcome["worker-tcp"] == "answered as Worker"
    assert marker.read_text().count("ran") >= 2  # on the scheduler and on a worker


def test_another_local_process_cannot_use_the_sweeps_local_cluster(tiny, tmp_path):
    import distributed

    reference = run_study(load_study(tiny), tmp_path / "reference.parquet", threads=1)
    marker = tmp_path / "ran.txt"
    seen: dict[str, object] = {}

    def attack_while_it_runs(done: int) -> None:
        if done == 1:  # the cluster is up and working
            client = distributed.default_client()
            address = client.scheduler.address
            worker = next(iter(client.scheduler_info()["workers"]))
            seen["address"], seen["worker"] = address, worker
            seen["outcome"] = _attack(address, marker, worker)

    table = run_study(load_study(tiny), tmp_path / "dask.parquet", dask_local=2, on_chunk=attack_while_it_runs)
    assert str(seen["address"]).startswith("tls://127.0.0.1:") and str(seen["worker"]).startswith("tls://127.0.0.1:")
    outcome = seen["outcome"]
    assert isinstance(outcome, dict) and set(outcome) == {"plain", "tcp", "own-certificate", "worker-tcp"}
    assert all(v.startswith("refused") for v in outcome.values()), outcome
    assert not marker.exists()  # no code of the other process ran anywhere
    _same(table, reference)  # and the sweep itself is unchanged


def test_a_users_tls_scheduler_takes_a_security_object(tiny, tmp_path):
    from distributed import LocalCluster
    from distributed.security import Security

    security = Security.temporary()
    reference = run_study(load_study(tiny), tmp_path / "reference.parquet", threads=1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1", protocol="tls://",
                      security=security, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        with pytest.raises(StudyError, match=f"{address} is a TLS scheduler, and no client certificate is "
                                             "configured: pass `security`"):  # Dask's config has none here
            run_study(load_study(tiny), tmp_path / "none.parquet", scheduler=address)
        start = time.monotonic()
        with pytest.raises(StudyError, match=f"cannot reach the Dask scheduler at {address}.*TLS certificate"):
            run_study(load_study(tiny), tmp_path / "other.parquet", scheduler=address, security=Security.temporary())
        assert time.monotonic() - start < 12.0  # [s]: SCHEDULER_TIMEOUT is 8
        table = run_study(load_study(tiny), tmp_path / "tls.parquet", scheduler=address, security=security)
        # the command line takes the certificates from Dask's configuration, as the README says
        files = {}
        for name, pem in (("ca.pem", security.tls_ca_file), ("client.pem", security.tls_client_cert),
                          ("client-key.pem", security.tls_client_key)):
            files[name] = tmp_path / name
            files[name].write_text(pem)
        env = dict(ENV, DASK_DISTRIBUTED__COMM__REQUIRE_ENCRYPTION="True",
                   DASK_DISTRIBUTED__COMM__TLS__CA_FILE=str(files["ca.pem"]),
                   DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT=str(files["client.pem"]),
                   DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY=str(files["client-key.pem"]))
        proc = subprocess.run([sys.executable, "-m", "lapgrasp.cli", "sweep", str(tiny), "--out",
                               str(tmp_path / "cli.parquet"), "--scheduler", address, "--quiet"],
                              capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr[-2000:]
    _same(table, reference)
    _same(pd.read_parquet(tmp_path / "cli.parquet"), reference)


def test_security_is_for_a_scheduler(tiny, tmp_path):
    from distributed.security import Security

    with pytest.raises(StudyError, match="`security` is the TLS configuration of a `scheduler`"):
        run_study(load_study(tiny), tmp_path / "x.parquet", dask_local=1, security=Security())


# -- B. a run's files: all or nothing -----------------------------------------------------------------


def _scenario(path: Path, **changes: str) -> Path:
    text = FIG7.replace('name = "paper-fig7"', 'name = "mixed"')
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    return path


def _file_size_limit(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write gets EFBIG instead of the process dying
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_second_run_that_hits_the_file_size_limit_leaves_the_first_whole(fmt, tmp_path):
    out = tmp_path / "out"
    first = _scenario(tmp_path / "first.toml", **{"duration = 30.0": "duration = 1.0"})
    # the second run's table is 10,000 rows at its full rate, about 2 MB as CSV and 1.5 MB as Parquet; its figure 0.1 MB
    second = _scenario(tmp_path / "second.toml", **{"duration = 30.0": "duration = 5.0", "dt = 0.001": "dt = 0.0005",
                                                    "kp = 2.4": "kp = 99.0"})
    assert main(["simulate", str(first), "--out", str(out), "--format", fmt]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    table = "mixed.csv" if fmt == "csv" else "mixed.parquet"
    assert set(before) == {table, "mixed.png", "mixed.md"} | ({"mixed.json"} if fmt == "csv" else set())

    limit = 1_000_000  # [bytes]: the figure, the JSON and the Markdown fit; the table does not
    proc = subprocess.run([sys.executable, "-m", "lapgrasp.cli", "simulate", str(second), "--out", str(out),
                           "--format", fmt, "--full-rate"], capture_output=True, text=True, timeout=300, env=ENV,
                          preexec_fn=_file_size_limit(limit))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"lapgrasp simulate: error: {out / table}: cannot write it: File too large")
    assert "no file of this set was replaced" in lines[0] and "ulimit -f" in lines[0]
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before  # every file of the first run byte for byte, and no temporary left beside them

    proc = subprocess.run([sys.executable, "-m", "lapgrasp.cli", "simulate", str(second), "--out", str(out),
                           "--format", fmt, "--full-rate"], capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 0, proc.stderr  # without the limit the second run replaces the whole set
    assert sorted(p.name for p in out.iterdir()) == sorted(before)
    assert all((out / name).read_bytes() != old for name, old in before.items())


def test_a_failed_move_puts_every_file_back(tmp_path, monkeypatch):
    names = ["a.csv", "a.json", "a.png"]
    for name in names:
        (tmp_path / name).write_text(f"old {name}")
    real = os.replace
    moved: list[str] = []

    def replace(src, dst):
        if Path(dst).name == "a.png" and Path(src).name.endswith(".tmp.png") and len(moved) == 2:
            raise OSError(28, "No space left on device")  # the third move, after two have happened
        if Path(src).name.startswith(".a."):
            moved.append(Path(dst).name)
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OutputError, match=r"a.png: cannot replace it .*No space left on device.*free some space"):
        with write_together():
            for name in names:
                atomic_write_text(tmp_path / name, f"new {name}")
    assert moved[:2] == ["a.csv", "a.json"]
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {n: f"old {n}" for n in names}


def test_a_block_that_fails_after_its_writes_replaces_nothing_and_a_new_file_is_not_left(tmp_path):
    (tmp_path / "a.csv").write_text("old")
    with pytest.raises(RuntimeError, match="plot failed"), write_together() as files:
        atomic_write_text(tmp_path / "a.csv", "new")
        atomic_write_text(tmp_path / "b.json", "new")
        assert files.paths == [tmp_path / "a.csv", tmp_path / "b.json"]
        assert (tmp_path / "a.csv").read_text() == "old" and not (tmp_path / "b.json").exists()
        raise RuntimeError("plot failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"] and (tmp_path / "a.csv").read_text() == "old"


def test_a_single_write_that_fails_names_its_file_not_the_temporary(tmp_path):
    target = tmp_path / "t.csv"
    target.write_text("old")

    def full(tmp: str) -> None:
        raise OSError(28, "No space left on device", tmp)

    with pytest.raises(OutputError) as e:
        lapgrasp._io.atomic_write(target, full)
    assert str(e.value).startswith(f"{target}: cannot write it: No space left on device; the previous file keeps")
    assert ".tmp" not in str(e.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"] and target.read_text() == "old"


# -- C. bounded reads ---------------------------------------------------------------------------------


def _constant_parquet(path: Path, rows: int, columns: list[str], meta: dict[bytes, bytes]) -> Path:
    """``rows`` rows of zeros: a few MB on disk whatever ``rows``; written a million rows at a time."""
    block = 1_000_000
    zeros = pa.array(np.zeros(block))
    table = pa.table({c: zeros for c in columns}).replace_schema_metadata(meta)
    with pq.ParquetWriter(path, table.schema, compression="zstd") as writer:
        for _ in range(rows // block):
            writer.write_table(table, row_group_size=block)
    return path


#: A section5 run's columns (21: t, seven per joint, the tip's six) and a sidecar that names its robot.
RUN_COLUMNS = ["t"] + [f"{k}_joint{j}" for j in (1, 2) for k in ("q", "q_ref", "e", "v", "a", "tau", "d")] + \
    [f"tip{r}_{a}" for r in ("", "_ref") for a in "xyz"]
RUN_META = {b"lapgrasp": json.dumps({"robot": "section5_two_link", "dt": 0.001}).encode()}


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    """A run file of 10,000,000 rows x 21 columns (2.1e8 values, 1.7 GB as float64) that is about 1 MB."""
    return _constant_parquet(tmp_path_factory.mktemp("bomb") / "bomb.parquet", 10_000_000, RUN_COLUMNS, RUN_META)


def test_a_parquet_run_too_large_to_read_is_refused_from_its_footer_before_memory_grows(bomb):
    assert bomb.stat().st_size < 5_000_000
    code = textwrap.dedent(f"""
        import resource, time
        import pandas, pyarrow as pa, pyarrow.parquet  # imported before the measurement: reading needs them
        from lapgrasp.exceptions import LimitExceeded
        from lapgrasp.results import SimulationResult
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        start = time.perf_counter()
        try:
            SimulationResult.load({str(bomb)!r})
        except LimitExceeded as e:
            print(repr(str(e)), e.limit, e.value, e.maximum)
        print(time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before,
              pa.total_allocated_bytes())
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=ENV)
    assert proc.returncode == 0, proc.stderr
    refusal, measured = proc.stdout.strip().splitlines()
    message, name, value, maximum = refusal.rsplit(" ", 3)
    assert (name, float(value), float(maximum)) == ("max_cells", 21e7, limits.DEFAULTS["max_cells"])
    assert f"{bomb}: the number of values in its table (10,000,000 rows x 21 columns)" in message
    assert "--max-cells N, LAPGRASP_MAX_CELLS" in message
    seconds, grown_kb, arrow_bytes = (float(x) for x in measured.split())
    assert seconds < 2.0  # [s]; measured 0.004 s
    assert grown_kb < 30_000  # peak RSS [kB]: reading it would take 1.7 GB; measured 7 MB
    assert arrow_bytes < 1_000_000  # nothing decompressed


@pytest.mark.parametrize("command", [["identify", "{bomb}", "--out", "{tmp}/ident"],
                                     ["view", "{bomb}", "--html", "{tmp}/v.html"],
                                     ["report", "{bomb}", "--out", "{tmp}/report"]])
def test_identify_view_and_report_refuse_it_in_one_line(command, bomb, tmp_path, capsys):
    argv = [a.format(bomb=bomb, tmp=tmp_path) for a in command]
    start = time.monotonic()
    assert main(argv) == 2
    assert time.monotonic() - start < 10.0  # [s]
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"lapgrasp {command[0]}: error: {bomb}: the number of values in its table (10,000,000 rows" in err
    assert "raise it with --max-cells N" in err
    assert not any(tmp_path.iterdir())


def test_a_study_table_too_large_to_read_is_refused_by_the_sweep(tiny, bomb):
    start = time.monotonic()
    with pytest.raises(LimitExceeded, match=r"bomb.parquet: the number of values in its table \(10,000,000 rows"):
        run_study(load_study(tiny), bomb)  # a resumed sweep reads its table first
    assert time.monotonic() - start < 10.0  # [s]


def test_the_limit_is_raised_by_flag_and_environment(tmp_path, monkeypatch, capsys):
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path / "run")]) == 0
    run = tmp_path / "run" / "paper-fig6.csv"
    capsys.readouterr()
    assert main(["--max-cells", "1000", "identify", str(run), "--out", str(tmp_path / "i")]) == 2
    err = capsys.readouterr().err
    assert "the number of values in its table (" in err and "over the limit of 1,000 (" in err
    monkeypatch.setenv("LAPGRASP_MAX_CELLS", "1000")
    with pytest.raises(LimitExceeded, match="over the limit of 1,000"):
        SimulationResult.load(run)
    monkeypatch.setenv("LAPGRASP_MAX_CELLS", str(10**9))
    assert len(SimulationResult.load(run).t) > 1000


def test_a_csv_run_is_counted_before_pandas_parses_it(tmp_path, monkeypatch):
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path)]) == 0
    run = tmp_path / "paper-fig6.csv"
    rows = run.read_text().count("\n") - 1
    columns = run.read_text().splitlines()[0].count(",") + 1

    def no_parse(*args, **kwargs):
        raise AssertionError("pandas.read_csv was called")

    old_mac = tmp_path / "cr.csv"  # lines ended by \r alone, which pandas reads as lines too
    old_mac.write_bytes(run.read_bytes().replace(b"\n", b"\r"))
    (tmp_path / "cr.json").write_bytes((tmp_path / "paper-fig6.json").read_bytes())
    with limits.raised(max_cells=rows * columns - 1), monkeypatch.context() as m:
        m.setattr(pd, "read_csv", no_parse)
        for path in (run, old_mac):
            with pytest.raises(LimitExceeded, match=rf"{path.name}: the number of values in its table \({rows:,} "
                                                    rf"rows x {columns} columns\)"):
                SimulationResult.load(path)
    with limits.raised(max_cells=rows * columns):  # exactly at the limit: counted, and read
        assert len(SimulationResult.load(run).t) == rows


def test_json_documents_are_sized_before_they_are_parsed(tmp_path, monkeypatch):
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path)]) == 0
    sidecar = tmp_path / "paper-fig6.json"
    sidecar.write_text(sidecar.read_text()[:-2] + ', "padding": "' + "x" * 5000 + '"}\n')
    ident = tmp_path / "identified.json"
    ident.write_text('{"kind": "lapgrasp-identification", "estimate": [' + "0, " * 3000 + "0]}")

    def no_parse(*args, **kwargs):
        raise AssertionError("json.loads was called")

    with limits.raised(max_json_bytes=4000), monkeypatch.context() as m:
        m.setattr(json, "loads", no_parse)
        with pytest.raises(LimitExceeded, match=r"paper-fig6.json: the size of its JSON \[bytes\] is .*over the "
                                                r"limit of 4,000.*--max-json-bytes N, LAPGRASP_MAX_JSON_BYTES"):
            SimulationResult.load(tmp_path / "paper-fig6.csv")
        with pytest.raises(LimitExceeded, match="identified.json: the size of its JSON"):
            Identification.load(ident)
    assert SimulationResult.load(tmp_path / "paper-fig6.csv").info["padding"] == "x" * 5000


def test_a_parquet_footer_too_large_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "footer.parquet"
    table = pa.table({"t": [0.0, 1.0]}).replace_schema_metadata({b"lapgrasp": b'"' + b"x" * 200_000 + b'"'})
    pq.write_table(table, path)
    with limits.raised(max_json_bytes=100_000), pytest.raises(
            LimitExceeded, match=r"footer.parquet: the size of its Parquet footer \(its metadata\) \[bytes\]"):
        SimulationResult.load(path)
