"""Gain studies: thousands of closed loops, on a laptop or a Dask cluster, resumable.

A study runs a base scenario at many points of a parameter space: any key its law varies per point (its gains on all
joints or one, ``kp_wrist_pitch``, its model error ``model_scale``, ...), disturbance magnitude, reference
amplitude and frequency. Points are sampled on a grid, at
random or by Latin hypercube (scipy), from a seed, and run in chunks by the
batched simulator (:mod:`lapgrasp.batch`); a chunk is the unit of work an
executor hands out: in this process (default), in local processes, or on a
Dask distributed cluster. The numbers do not depend on the executor or the
chunking: each point's arithmetic is the same whatever batch it is in.

Storage. A sweep into ``OUT`` (``--out OUT``, say ``study.parquet``) keeps::

    OUT                   the finished table: one Parquet file, a row per point
                          (columns: COLUMNS), written once, atomically, when
                          every point has run
    OUT.parts/            while the study runs: one Parquet file per finished
      chunk-00000042.parquet   chunk (named by its first point), each written
                          atomically; readable as it stands, with
                          pandas.read_parquet("OUT.parts"); removed once OUT
                          is written
    OUT.lock              an empty file whose lock (flock) a sweep holds while
                          it writes; a second sweep into OUT refuses at once.
                          It may stay behind; without a sweep holding it, it
                          means nothing

A study killed at any moment, SIGKILL included, keeps every finished chunk in
``OUT.parts`` (a temporary file of a chunk being written is ignored), and the
rerun skips them and ends with the same ``OUT`` as an uninterrupted run. A
chunk's write costs the same whatever the study's size. Ctrl-C (or SIGINT)
cancels the pending chunks, stops the worker processes and leaves with
KeyboardInterrupt within about a second, the finished chunks on disk.

Every file carries the study's key in its Parquet metadata
(``lapgrasp_study_key``), with a hash of each thing the numbers depend on
(``lapgrasp_key_parts``): the study spec, the base scenario as resolved (its
spec after the study's overrides), the robot description (the bytes of the
URDF, rendered when the source is xacro, and its xacro arguments) and
lapgrasp's version. A rerun against a table of another key refuses, naming
what changed; so does one whose rows are not points of the study, or repeat one.

Limits, checked before anything is allocated: at most :data:`MAX_POINTS`
points per study (raise it with ``load_study(..., max_points=N)``), counted
from the axes (or ``samples``) before the points are laid out; a chunk is
held in memory whole, so ``chunk_size`` is at most the limit too. Worker
processes are capped at the number of chunks and of CPUs, and a
``--scheduler`` must be ``tcp://HOST:PORT`` (or ``tls://``) and answer as a
Dask scheduler within :data:`SCHEDULER_TIMEOUT` seconds. A study file that is
not UTF-8 TOML, or any value of the wrong shape, is one line of
:class:`StudyError`.

Study file (TOML)::

    name = "section5-gains"
    base = "paper-fig7"               # a scenario name or file
    method = "grid"                   # grid | random | lhs
    samples = 200                     # random and lhs: number of points
    seed = 0                          # 0 <= seed < 2**63
    chunk_size = 256                  # points per unit of work
    duration = 10.0                   # ? overrides the base scenario's [s]
    integrator = "euler"              # ? overrides the base scenario's
    band = 0.01                       # ? rejection band [rad], default the base's

    [parameters]                      # each: values = [...], or min/max (+ count for a grid, log)
    kp = { min = 1.0, max = 30.0, count = 8, log = true }
    ki = { min = 0.2, max = 20.0, count = 8, log = true }
    kd = { values = [4.2, 21.0] }
    disturbance_scale = { values = [0.5, 1.0, 2.0] }   # x the base disturbance
    amplitude_scale = { values = [1.0] }               # x the base sinusoid's amplitude
    omega = { values = [1.0] }                         # the base sinusoid's frequency [rad/s]
    model_scale = { values = [1.0] }                   # controller inertias x this (model error)
    observer_gain = { values = [20.0, 200.0] }         # observer laws: K_O [1/s] (observer_gain_<joint>)
    effort_scale = { values = [0.5, 1.0] }             # saturating bases: x the effort limits
    payload_mass = { values = [0.5, 2.0] }             # bases with a [payload]: its mass [kg]

A task-space base (``trocar-gains``: ``panda-trocar-suture``) varies its tip's gains instead, on every world
axis or one (``kp_x``, ``kd_y``, ``ki_z``; ``ki = 0`` is PD), and its RCM's::

    rcm_gains_kp = { values = [40000.0, 67500.0] }     # the RCM's gains
    rcm_gains_kd = { values = [450.0] }
    rcm_gains_ki = { values = [3375000.0] }

and its table adds the tip and RCM errors measured as the loop ran (:data:`lapgrasp.loop.TASK_METRICS`).

The package is three modules: :mod:`~lapgrasp.studies.spec` (the file, its parameters and their sampling),
:mod:`~lapgrasp.studies.store` (the Parquet table and its parts) and :mod:`~lapgrasp.studies.executors`
(this process, local processes, a Dask cluster); their public names are all importable from here.
"""

from __future__ import annotations

from ..exceptions import StudyError  # the error every step of a study raises
from .executors import SCHEDULER_TIMEOUT, check_scheduler, run_chunk, run_rows, run_study, run_study_chunk, worker_count
from .spec import (
    COLUMNS,
    KEY_PARTS,
    MAX_POINTS,
    MAX_STUDY_FILE_BYTES,
    METHODS,
    SETUP,
    STUDY_DIR,
    Study,
    estimate_bytes,
    from_mapping,
    json_schema,
    lapgrasp_version,
    law_columns,
    load_study,
    metric_names,
    shipped_studies,
)
from .store import Store, lock_path, parts_dir

__all__ = [
    "COLUMNS", "KEY_PARTS", "MAX_POINTS", "MAX_STUDY_FILE_BYTES", "METHODS", "SCHEDULER_TIMEOUT", "SETUP",
    "STUDY_DIR", "Store", "Study", "StudyError", "check_scheduler", "estimate_bytes", "from_mapping", "json_schema",
    "lapgrasp_version", "law_columns", "load_study",
    "lock_path", "metric_names", "parts_dir", "run_chunk", "run_rows", "run_study", "run_study_chunk",
    "shipped_studies", "worker_count",
]
