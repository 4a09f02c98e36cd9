"""Running a study's chunks: in this process, in local processes, or on a Dask cluster."""

from __future__ import annotations

import math
import os
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from .._io import first_line, require, show
from ..exceptions import StudyError
from .spec import Study, from_mapping, law_columns, metric_names
from .store import Store

if TYPE_CHECKING:  # pragma: no cover
    import multiprocessing.context
    from concurrent.futures import Future, ProcessPoolExecutor

    import pandas as pd
    from distributed import Client, LocalCluster
    from distributed.security import Security


#: What a task of :func:`map_processes` returns.
_R = TypeVar("_R")




def run_chunk(spec: Mapping[str, Any], ids: list[int], threads: int = 1, max_points: int | None = None,
              key: str | None = None, name: str | None = None) -> list[dict[str, Any]]:
    """Run the points ``ids`` of the study ``spec`` (a worker's entry: the spec pickles, a Study need not).

    Args:
        spec: The study's validated mapping (:attr:`Study.spec`).
        ids: The points to run.
        threads: Threads for the batch (:func:`lapgrasp.batch.simulate_batch`).
        max_points: The limit the sweep's study was validated against.
        key: The sweep's :attr:`Study.key`: a worker whose files or lapgrasp differ refuses rather
            than compute other numbers.
        name: The study's name when ``spec`` has none (a file's stem).
    """
    study = from_mapping(spec, name or spec.get("name", "study"), max_points=max_points)
    if key is not None and study.key != key:
        raise StudyError(f"this worker's study {study.name!r} is not the sweep's (key {study.key}, not {key}): its "
                         "base scenario, robot description or lapgrasp version differ; give every worker the same")
    return run_study_chunk(study, ids, threads)


def run_study_chunk(study: Study, ids: list[int], threads: int = 1) -> list[dict[str, Any]]:
    """Run the points ``ids`` of ``study``; one row per point. Never raises for a point.

    A chunk that fails as a whole is rerun point by point, so one bad point is
    recorded as failed with its reason and the others still run.

    Args:
        study: The study.
        ids: The points to run.
        threads: Threads for the batch (:func:`lapgrasp.batch.simulate_batch`).
    """
    rows = study.points.set_index("point").loc[ids].reset_index()
    start = time.perf_counter()
    try:
        out = run_rows(study, rows, threads)
    except Exception:  # isolate the failing point(s)
        out = []
        for i in range(len(rows)):
            single = rows.iloc[i:i + 1]
            t0 = time.perf_counter()
            try:
                out += run_rows(study, single, threads)
            except Exception as e:  # noqa: BLE001 - recorded, never raised
                row = single.iloc[0].to_dict()
                row["point"] = int(row["point"])  # a row of floats made it one
                row.update({m: math.nan for m in metric_names(study)})
                row.update(stable=False, diverged=False, status="failed",
                           reason=f"{type(e).__name__}: {e}".splitlines()[0][:300])
                out.append(row)
            out[-1]["run_time"] = time.perf_counter() - t0
        return out
    per_point = (time.perf_counter() - start) / max(len(rows), 1)
    for row in out:
        row["run_time"] = per_point
    return out




def run_rows(study: Study, rows: pd.DataFrame, threads: int) -> list[dict[str, Any]]:
    """Run the points ``rows`` (a table like ``study.points``) as one batch; one result row per point.

    Raises whatever the batch raises; :func:`run_chunk` is the caller that never does.

    Args:
        study: The study.
        rows: The points, a table like ``study.points``.
        threads: Threads for the batch (:func:`lapgrasp.batch.simulate_batch`).
    """
    from ..batch import simulate_batch

    robot, controller, reference, disturbance, kwargs = study.base.build()
    overrides = {key: rows[columns].to_numpy(dtype=float).T for key, columns in law_columns(controller).items()}
    limit = controller.limit
    extra: dict[str, Any] = {}
    if kwargs.get("payload") is not None:
        extra.update(payload=kwargs["payload"], payload_mass=rows["payload_mass"].to_numpy(dtype=float))
    result = simulate_batch(
        robot, controller, overrides, reference, disturbance, kwargs["duration"], kwargs["dt"],
        disturbance_scale=rows["disturbance_scale"].to_numpy(dtype=float),
        amplitude_scale=rows["amplitude_scale"].to_numpy(dtype=float),
        omega=rows["omega"].to_numpy(dtype=float) if hasattr(reference, "omega") else None,
        effort_limit=limit[:, None] * rows["effort_scale"].to_numpy(dtype=float)[None, :]
        if limit is not None else None,
        integrator=kwargs["integrator"], control_dt=kwargs["control_dt"], q0=kwargs["q0"], v0=kwargs["v0"],
        start=kwargs["start"],
        band=study.band, threads=threads, backend=kwargs.get("backend", "compiled"),
        components=kwargs.get("components", ()), **extra,
    )
    out = []
    for i, row in enumerate(rows.to_dict("records")):
        row.update({m: float(result.metrics[m][i]) for m in result.metrics})
        diverged = bool(result.diverged[i])
        row.update(stable=bool(result.stable[i]), diverged=diverged, status="diverged" if diverged else "ok",
                   reason=f"non-finite state at t = {result.diverged_at[i]:.6g} s" if diverged else "")
        out.append(row)
    return out


# -- storage ---------------------------------------------------------------------




#: Seconds within which a ``--scheduler`` must answer as a Dask scheduler.
SCHEDULER_TIMEOUT = 8.0
_SCHEDULER = re.compile(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


def check_scheduler(address: object) -> str:
    """``address`` if it is a Dask scheduler address, ``tcp://HOST:PORT`` or ``tls://HOST:PORT``.

    Args:
        address: The address given (``--scheduler``).

    Raises:
        StudyError: anything else.
    """
    match = _SCHEDULER.fullmatch(address) if isinstance(address, str) else None
    if not isinstance(address, str) or match is None or not 1 <= int(match[3]) <= 65535:
        raise StudyError(f"`scheduler` {show(address)} is not a Dask scheduler address; give tcp://HOST:PORT "
                         "(or tls://HOST:PORT), PORT from 1 to 65535")
    return address


def _identify(address: str, timeout: float, security: Security | None = None) -> Any:
    """What the server at ``address`` says it is (Dask's ``identity`` call), within about ``timeout`` seconds.

    ``security`` is the TLS configuration to connect with (default: Dask's config, ``distributed.comm.tls.*``).

    Runs on an event loop of its own in a thread of its own, so a caller's
    running loop (Jupyter's) does not matter, and a server that accepts and
    says nothing cannot hold it past the timeout.

    Raises:
        TimeoutError: no answer in time; OSError: no connection; anything Dask's decoder raises on garbage.
    """
    import asyncio
    import threading

    from distributed.comm.core import connect
    from distributed.security import Security

    async def ask() -> Any:
        args = (security or Security()).get_connection_args("client")
        comm = await connect(address, timeout=timeout, **args)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> Any:
        try:  # Dask's own timeout covers connecting; this one, a server that then says nothing
            return await asyncio.wait_for(ask(), timeout + 0.5)
        except asyncio.TimeoutError:
            raise TimeoutError from None

    outcome: dict[str, Any] = {}

    def check() -> None:
        try:
            outcome["reply"] = asyncio.run(bounded())
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            outcome["error"] = e

    thread = threading.Thread(target=check, name="lapgrasp-scheduler-check", daemon=True)  # never holds exit
    thread.start()
    thread.join(timeout + 1.5)
    if "error" in outcome:
        raise outcome["error"]
    if "reply" not in outcome:
        raise TimeoutError
    return outcome["reply"]


def _connect(scheduler: str, timeout: float = SCHEDULER_TIMEOUT, security: Security | None = None) -> Client:
    """A Client of the Dask scheduler at ``scheduler`` (TLS as ``security`` says), or a one-line StudyError.

    Within ``timeout`` s.
    """
    from distributed import Client
    from distributed.security import Security

    configured = security or Security()  # Dask's config (distributed.comm.tls.*) unless given
    if scheduler.startswith("tls://") and configured.get_connection_args("client").get("ssl_context") is None:
        raise StudyError(f"{scheduler} is a TLS scheduler, and no client certificate is configured: pass "
                         "`security` (a distributed.security.Security), or set Dask's distributed.comm.tls.ca-file, "
                         "distributed.comm.tls.client.cert and .key (DASK_DISTRIBUTED__COMM__TLS__CA_FILE, ...)")
    if scheduler.startswith("tcp://") and configured.require_encryption:
        raise StudyError(f"{scheduler} is plain TCP, and the TLS configuration requires encryption; give its "
                         "tls:// address")
    start = time.monotonic()
    probe = timeout - 3.0
    try:
        reply = _identify(scheduler, probe, security)
    except TimeoutError as e:  # before OSError: from Python 3.11 on, TimeoutError is one
        raise StudyError(f"{scheduler} accepted the connection but did not answer as a Dask scheduler within "
                         f"{probe:g} s; is it one?") from e
    except OSError as e:
        raise StudyError(f"cannot reach the Dask scheduler at {scheduler} within {probe:g} s: {first_line(e)}"
                         ) from e
    except Exception as e:  # noqa: BLE001 - whatever a stranger's bytes make Dask's decoder raise
        raise StudyError(f"{scheduler} answered with bytes that are not a Dask message ({type(e).__name__} "
                         "decoding them); is it a Dask scheduler?") from e
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise StudyError(f"{scheduler} answered, but as {show(kind or type(reply).__name__, 40)}, not as a Dask "
                         "scheduler; give the scheduler's address")
    try:
        return Client(  # the default client; security=None is Dask's config, as Client's own default
            scheduler, timeout=max(timeout - (time.monotonic() - start), 1.0), security=security)
    except (OSError, TimeoutError) as e:
        raise StudyError(f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s: {first_line(e)}"
                         ) from e


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the CPUs this process may run on
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def worker_count(requested: int, chunks: int) -> int:
    """Workers worth starting: no more than the chunks to run or the CPUs.

    Args:
        requested: The workers asked for.
        chunks: The chunks to run.
    """
    return max(1, min(requested, chunks, _cpus()))


def _spawn() -> multiprocessing.context.SpawnContext:
    import multiprocessing

    return multiprocessing.get_context("spawn")


def _ignore_sigint() -> None:
    """In a worker process: Ctrl-C is the parent's to handle (it stops the workers)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def map_processes(function: Callable[..., _R], tasks: Sequence[tuple[Any, ...]], workers: int,
                  collect: Callable[[tuple[Any, ...], _R], None]) -> None:
    """Run ``function(*task)`` for every task in ``workers`` spawned processes, collecting each as it finishes.

    Studies and the experiments share it. Spawned, not forked: numba's worker threads do not survive a fork
    of a process that has started them. Ctrl-C is the parent's: it stops the workers at once, after
    collecting the tasks that finished meanwhile; any error stops them too, and is raised.

    Args:
        function: A module-level function (or a :func:`functools.partial` of one): it is pickled.
        tasks: Its positional arguments, one tuple per call.
        workers: The processes to start (at most one per task).
        collect: Called in this process with ``(task, result)`` in the order the tasks finish.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(tasks))), initializer=_ignore_sigint,
                               mp_context=_spawn())
    futures: dict[Future[_R], tuple[Any, ...]] = {}
    try:
        futures = {pool.submit(function, *task): task for task in tasks}
        collected: set[Future[_R]] = set()
        try:
            for future in as_completed(futures):
                collected.add(future)
                collect(futures[future], future.result())
        except KeyboardInterrupt:
            for future, task in futures.items():  # keep what finished meanwhile: a write each, milliseconds
                if future not in collected and future.done() and not future.cancelled() \
                        and future.exception() is None:
                    collect(task, future.result())
            raise
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)


def _run_processes(chunks: list[list[int]], spec: dict[str, Any], threads: int, study: Study, workers: int,
                   collect: Callable[[list[dict[str, Any]]], None]) -> None:
    tasks = [(spec, ids, threads, study.max_points, study.key, study.name) for ids in chunks]
    map_processes(run_chunk, tasks, workers, lambda _task, rows: collect(rows))


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel a process pool's pending work and stop its workers now: a chunk in flight may take minutes."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # terminate_workers() is 3.14's
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(2.0)


def local_cluster(workers: int) -> tuple[LocalCluster, Client]:
    """A Dask LocalCluster of ``workers`` processes on 127.0.0.1 that only this process can use, and its Client.

    Every connection to it, between its scheduler, nannies and workers as from
    the client, is TLS with mutual authentication against a certificate made for
    this cluster alone (:meth:`distributed.security.Security.temporary`), which
    lives in this process's memory and the workers' it starts. Another local
    process can reach the ports, but not complete a handshake: it cannot submit
    work, read results or run code on the scheduler (``run_on_scheduler``).

    Args:
        workers: The worker processes to start, one thread each.

    Raises:
        MissingExtra: ``cryptography`` (which makes the certificate) is not installed.
    """
    require("cryptography", "studies", "the Dask LocalCluster's TLS certificate")
    from distributed import Client, LocalCluster
    from distributed.security import Security

    security = Security.temporary()  # a key and self-signed certificate of this run's, in memory
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           protocol="tls://", security=security, dashboard_address=None)
    try:
        client = Client(cluster.scheduler_address, security=security,
                        timeout=SCHEDULER_TIMEOUT)  # ours: no probe needed
    except BaseException:
        cluster.close(timeout=2)
        raise
    return cluster, client


def run_study(
    study: Study,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_local: int | None = None,
    security: Security | None = None,
    threads: int | None = None,
    progress: bool = False,
    on_chunk: Callable[[int], None] | None = None,
) -> pd.DataFrame:
    """Run the unfinished points of ``study`` into the Parquet file ``out``; return the table.

    Finished chunks go to ``OUT.parts/`` as they come, and ``out`` is written
    once every point has run (the module docstring has the layout). The lock
    ``OUT.lock`` is held throughout.

    Args:
        study: The study.
        out: The results table to write (a ``.parquet`` file).
        workers: Local worker processes (``None``: run in this process); at most one per chunk and per CPU.
        scheduler: A Dask scheduler address (``tcp://HOST:PORT``); it must answer within
            :data:`SCHEDULER_TIMEOUT` seconds.
        dask_local: Start a Dask LocalCluster of this many workers on 127.0.0.1 (capped as ``workers``), TLS
            with a certificate of this run's that no other process has (:func:`local_cluster`).
        security: How to reach ``scheduler`` over TLS (a :class:`distributed.security.Security`); default:
            Dask's configuration (``distributed.comm.tls.*``, or ``DASK_DISTRIBUTED__COMM__TLS__...``).
        threads: Threads for Pinocchio per chunk (default: 2 in this process, 1 in workers).
        progress: Show a progress bar with an ETA (tqdm) on standard error.
        on_chunk: Called with the number of finished chunks after each one is written.

    Raises:
        StudyError: a results file of another study, a sweep already writing ``out``, an
            unreachable scheduler or one that is not a Dask scheduler, bad options.
        KeyboardInterrupt: Ctrl-C; pending chunks are cancelled, workers stopped, finished chunks kept.
        LimitExceeded: a table at ``out`` (or a part) larger than ``max_cells``, refused from its footer.
    """
    out = Path(out)
    if sum(x is not None for x in (workers, scheduler, dask_local)) > 1:
        raise StudyError("choose one of `workers`, `scheduler` and `dask_local`")
    for label, value in (("workers", workers), ("dask_local", dask_local), ("threads", threads)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise StudyError(f"{label} must be >= 1, got {show(value)}")
    require("pyarrow", "studies", "a study's results table")
    if progress:
        require("tqdm", "studies", "the sweep's progress bar")
    if scheduler is not None or dask_local is not None:
        require("distributed", "studies", "a Dask executor")
    if security is not None and scheduler is None:
        raise StudyError("`security` is the TLS configuration of a `scheduler`; give one, or drop it (a "
                         "`dask_local` cluster makes its own)")
    client = _connect(check_scheduler(scheduler), security=security) if scheduler is not None else None
    try:
        store = Store(out, study)
        lock = store.acquire()
        try:
            chunks = study.chunks(store.load())
            if chunks:
                _execute(study, store, chunks, workers=workers, client=client, dask_local=dask_local,
                         threads=threads, progress=progress, on_chunk=on_chunk)
            return store.finish()
        finally:
            lock.release()
    finally:
        if client is not None:
            client.close(timeout=2)


def _execute(study: Study, store: Store, chunks: list[list[int]], *, workers: int | None, client: Client | None,
             dask_local: int | None, threads: int | None, progress: bool,
             on_chunk: Callable[[int], None] | None) -> None:
    bar = None
    if progress:
        from tqdm import tqdm

        todo = sum(len(c) for c in chunks)
        bar = tqdm(total=len(study.points), initial=len(study.points) - todo, unit="point", desc=study.name,
                   file=sys.stderr)
    count = 0

    def collect(rows: list[dict[str, Any]]) -> None:
        nonlocal count
        store.add(rows)
        count += 1
        if bar is not None:
            bar.update(len(rows))
        if on_chunk is not None:
            on_chunk(count)

    spec = study.spec  # as validated: the key hashes it, and each worker checks the key
    cluster = None
    try:
        if dask_local is not None:
            cluster, client = local_cluster(worker_count(dask_local, len(chunks)))
        if client is not None:
            _run_dask(client, chunks, spec, threads or 1, study, collect)
        elif workers is not None:
            _run_processes(chunks, spec, threads or 1, study, worker_count(workers, len(chunks)), collect)
        else:
            for ids in chunks:
                collect(run_study_chunk(study, ids, threads or 2))  # the study at hand, not rebuilt
    finally:
        if bar is not None:
            bar.close()
        if cluster is not None:  # and the client of it, which run_study did not open
            if client is not None:
                client.close(timeout=2)
            _close(cluster, 2.0 if sys.exc_info()[0] is not None else 20.0)  # Ctrl-C: at once


def _close(cluster: LocalCluster, timeout: float) -> None:
    """Close ``cluster`` within ``timeout`` s; past that, its worker processes end with this process.

    A worker that loaded numba and Pinocchio can take seconds to exit on a busy machine: every
    chunk is on disk by then, and that is no reason to fail the sweep.
    """
    try:
        cluster.close(timeout=timeout)
    except TimeoutError:
        pass


def _run_dask(client: Client, chunks: list[list[int]], spec: dict[str, Any], threads: int, study: Study,
              collect: Callable[[list[dict[str, Any]]], None]) -> None:
    """Run the chunks on the Dask cluster of ``client``; cancel those pending if interrupted."""
    from distributed import as_completed

    futures = [client.submit(run_chunk, spec, ids, threads, study.max_points, study.key, study.name,
                             pure=False, retries=3) for ids in chunks]
    try:
        for future in as_completed(futures):
            collect(future.result())
    except BaseException:
        try:
            client.cancel(futures)
        except Exception:  # noqa: BLE001, S110 - the client may be the thing that broke
            pass
        raise
