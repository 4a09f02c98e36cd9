"""Gain studies: thousands of closed loops, on a laptop or a Dask cluster, resumable.

A study runs a base scenario at many points of a parameter space: gains (all
joints, or one joint: ``kp_wrist_pitch``), disturbance magnitude, reference
amplitude and frequency, and model error. Points are sampled on a grid, at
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
    mismatch = { values = [1.0] }                      # controller inertias x this (model error)
    ko = { values = [20.0, 200.0] }                    # observer laws: K_O [1/s] (ko_<joint> per joint)
    effort_scale = { values = [0.5, 1.0] }             # saturating bases: x the effort limits
    payload_mass = { values = [0.5, 2.0] }             # bases with a [payload]: its mass [kg]

A task-space base (``trocar-gains``: ``panda-trocar-suture``) varies its tip's gains instead, on every world
axis or one (``kp_x``, ``kd_y``, ``ki_z``; ``ki = 0`` is PD), and its RCM's::

    rcm_kp = { values = [40000.0, 67500.0] }           # bases with an [rcm]: the RCM's gains
    rcm_kd = { values = [450.0] }
    rcm_ki = { values = [3375000.0] }

and its table adds the tip and RCM errors measured as the loop ran (:data:`lapgrasp.loop.TASK_METRICS`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from . import limits
from ._io import atomic_write, finite_number, first_line, magnitude, plain_name, require, show
from ._version import __version__
from .exceptions import LapgraspError, OutputError, StudyError
from .scenarios import Scenario, check_keys, load_scenario

if TYPE_CHECKING:  # pragma: no cover
    import multiprocessing.context
    from concurrent.futures import Future, ProcessPoolExecutor

    import pandas as pd
    from distributed import Client
    from filelock import BaseFileLock

    from ._typing import FloatArray
    from .controllers import AdaptiveComputedTorque, Controller, TaskSpaceComputedTorque
    from .parameters import Payload
    from .references import Reference

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


STUDY_DIR = Path(__file__).resolve().parent / "studies"
METHODS = ("grid", "random", "lhs")
SHARED = ("disturbance_scale", "amplitude_scale", "omega", "mismatch", "effort_scale")
#: Parameters a base scenario may offer: the mass [kg] of its ``[payload]`` (a column only when it has one).
OPTIONAL = ("payload_mass",)
#: Per-joint parameters: the gains and the observer gain K_O [1/s] (``ko``, observer laws only). A task-space
#: base's gains are its tip's, per world axis (``kp_x``...), with no ``ko``.
GAINS = ("kp", "kd", "ki", "ko")
#: The world axes a task-space base's tip gains are per.
TASK_AXES = ("x", "y", "z")
#: A task-space base's RCM gains (bases with an ``[rcm]`` only), one each.
RCM_GAINS = ("rcm_kp", "rcm_kd", "rcm_ki")
_TOP = {"name", "description", "base", "method", "samples", "seed", "chunk_size", "duration", "integrator", "band",
        "parameters"}
_RANGE = {"values", "min", "max", "count", "log"}

#: Points a study may have by default (about 0.1 GB of tables at this size); the limit in force is
#: ``lapgrasp.limits.get("max_points")``, raised by ``max_points=``, ``--max-points`` or ``LAPGRASP_MAX_POINTS``.
MAX_POINTS = limits.DEFAULTS["max_points"]
#: A study file is a few hundred bytes; anything past this is not one.
MAX_STUDY_FILE_BYTES = 1 << 20
#: Seconds within which a ``--scheduler`` must answer as a Dask scheduler.
SCHEDULER_TIMEOUT = 8.0
#: Rough memory of one point's rows (its parameters, its results, and their copies) [bytes per column].
_BYTES_PER_CELL = 8 * 3
#: Columns of a two-joint study's table (point, 6 gains, 4 others, 7 metrics, 5 more), for the estimate.
_COLUMNS = 23
_SEED_LIMIT = 2 ** 63
_KEY_PARTS = ("study spec", "base scenario", "robot description", "lapgrasp version")

#: Columns of the results table, after the point id and its parameters.
COLUMNS = {
    "point": "the point's index in the study",
    "kp_<joint>, kd_<joint>, ki_<joint>, ko_<joint>": "the gains the point ran with, per joint [1/s^2, 1/s, 1/s^3]"
                                                      " and the observer gain [1/s] (0 without an observer); "
                                                      "for the adaptive law Lambda [1/s], K_D [N m s/rad] and "
                                                      "K_I [N m/rad]",
    "kp_x, kd_x, ki_x, ... (task-space bases)": "the tip's gains per world axis [1/s^2, 1/s, 1/s^3]",
    "rcm_kp, rcm_kd, rcm_ki": "a task-space base's RCM gains [1/s^2, 1/s, 1/s^3] (bases with an [rcm])",
    "disturbance_scale, amplitude_scale, omega, mismatch, effort_scale": "the point's other parameters",
    "payload_mass": "the payload's mass [kg] (bases with a [payload] only)",
    "rms_error, max_error, error_after_settling": "[rad], over all joints",
    "rejection_time": "[s] to stay within the band; inf if never",
    "control_energy": "int |u|^2 dt [N^2 m^2 s]",
    "feedback_energy": "int |u - u_ff|^2 dt [N^2 m^2 s], u_ff the torque of exact tracking",
    "peak_torque": "[N m]",
    "saturated_fraction": "fraction of samples with a command at its limit",
    "tip_rms_error, tip_max_error, tip_error_after_settling, rcm_rms_error, rcm_max_error":
        "a task-space base's tip error |x_d - x| and RCM error [m], measured on the plant as the loop runs",
    "stable": "Routh-Hurwitz k_d k_p > k_i at every joint (a task-space base: every tip axis and the RCM)",
    "diverged": "the state became non-finite",
    "status": "ok, diverged or failed",
    "reason": "why a point failed or diverged",
    "run_time": "[s] of computation for the point (its chunk's time over its size)",
}


#: What each parameter a study may vary is, for the schema reference and editors.
PARAMETERS = {
    "kp": "k_p [1/s^2] on every joint (kp_<joint>: one; a task-space base: the tip's, kp_<axis>; adaptive: Lambda)",
    "kd": "k_d [1/s] on every joint (kd_<joint>: one; a task-space base: the tip's; adaptive: K_D [N m s/rad])",
    "ki": "k_i [1/s^3] on every joint (ki_<joint>: one; a task-space base: the tip's, 0 for PD; adaptive: K_I)",
    "ko": "the observer gain K_O [1/s] (observer laws; ko_<joint>: one joint)",
    "rcm_kp": "the RCM's k_p [1/s^2] (task-space bases with an [rcm])",
    "rcm_kd": "the RCM's k_d [1/s] (task-space bases with an [rcm])",
    "rcm_ki": "the RCM's k_i [1/s^3] (task-space bases with an [rcm])",
    "disturbance_scale": "the base disturbance x this",
    "amplitude_scale": "the base sinusoid's amplitude x this",
    "omega": "the base sinusoid's frequency [rad/s]",
    "mismatch": "the controller's inertial parameters x this (model error)",
    "effort_scale": "the effort limits x this (bases that saturate)",
    "payload_mass": "the payload's mass [kg] (bases with a [payload])",
}


def json_schema() -> dict[str, Any]:
    """A JSON Schema of study files (``docs/study.schema.json``, written by ``make schema``), for editors.

    It gives the top-level keys and every parameter a study may vary, each a list of values or a range.
    :func:`from_mapping` stays the judge (the base's joints and law decide which gains exist).
    """
    number = {"type": "number"}
    axis = {"type": "object", "additionalProperties": False,
            "properties": {"values": {"type": "array", "items": number, "minItems": 1}, "min": number,
                           "max": number, "count": {"type": "integer", "minimum": 1}, "log": {"type": "boolean"}},
            "anyOf": [{"required": ["values"]}, {"required": ["min", "max"]}]}
    named = {key: dict(axis, description=PARAMETERS[key]) for key in (*GAINS, *RCM_GAINS, *SHARED, *OPTIONAL)}
    gains = "|".join(GAINS)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "lapgrasp study",
        "description": "A lapgrasp study file (TOML); generated by `make schema`.",
        "type": "object", "required": ["base", "parameters"], "additionalProperties": False,
        "properties": {
            "name": {"type": "string", "description": "the study's name (default: the file's stem)"},
            "description": {"type": "string", "description": "a line about it"},
            "base": {"type": "string", "description": "a shipped scenario's name or a scenario file"},
            "method": {"enum": list(METHODS), "description": "grid (default), random or lhs (Latin hypercube)"},
            "samples": {"type": "integer", "minimum": 1, "description": "random and lhs: the number of points"},
            "seed": {"type": "integer", "minimum": 0, "maximum": _SEED_LIMIT - 1,
                     "description": "the sampling's seed, 0 to 2^63 - 1 (default 0)"},
            "chunk_size": {"type": "integer", "minimum": 1, "description": "points per unit of work (default 256)"},
            "duration": {"type": "number", "exclusiveMinimum": 0, "description": "overrides the base's [s]"},
            "integrator": {"type": "string", "description": "overrides the base's (rk4 or euler)"},
            "band": {"type": "number", "exclusiveMinimum": 0,
                     "description": "the rejection band [rad] (default: the base's, else 0.01)"},
            "parameters": {"type": "object", "minProperties": 1, "properties": named,
                           "patternProperties": {f"^({gains})_.+$": axis}, "additionalProperties": False},
        },
    }


def shipped_studies() -> dict[str, Path]:
    """The studies shipped with lapgrasp, by name."""
    return {p.stem: p for p in sorted(STUDY_DIR.glob("*.toml"))}


def _number(where: str, value: Any, *, positive: bool = False) -> float:
    return finite_number(where, value, StudyError, positive=positive)


def _integer(where: str, value: Any, lo: int, hi: int | None = None, what: str = "") -> int:
    """An integer in ``[lo, hi]``; ``what`` is the message's range, default from lo and hi."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        bounds = what or (f">= {lo}" if hi is None else f"from {lo} to {magnitude(hi)}")
        raise StudyError(f"{where} must be an integer {bounds}, got {show(value)}")
    return value


def _lapgrasp_version() -> str:
    return __version__


def _canonical(value: Any) -> bytes:
    """Canonical JSON of a spec: keys sorted, no whitespace; values JSON lacks (dates) as text."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str).encode()


def _hash(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def estimate_bytes(points: int, columns: int) -> int:
    """Rough memory [bytes] of a study of ``points`` points whose tables have ``columns`` columns.

    Args:
        points: The study's points.
        columns: Its tables' columns.
    """
    return points * columns * _BYTES_PER_CELL


def _check_points(count: int, max_points: int, columns: int, how: str) -> None:
    if count > max_points:
        need = estimate_bytes(count, columns)
        size = f"{need / 1e9:.3g} GB" if need < 10 ** 18 else f"about {magnitude(need)} bytes"
        raise StudyError(f"the study has {magnitude(count)} points ({how}), above the limit of {max_points:,} "
                         f"(its tables would take about {size} of memory); shrink it, or raise the limit with "
                         "max_points= (load_study, from_mapping), --max-points N or LAPGRASP_MAX_POINTS if you mean it")


@dataclass
class Study:
    """A validated study: its base scenario, parameter space and points.

    Attributes:
        name: The study's name.
        spec: The validated mapping (as in the file).
        base: The base scenario, with the study's overrides applied.
        points: One row per point: ``point`` and each parameter, per joint for gains.
        max_points: The point limit it was validated against (workers rebuild it with the same).
    """

    name: str
    spec: dict[str, Any]
    base: Scenario
    points: Any = field(repr=False)  # pandas.DataFrame
    max_points: int = MAX_POINTS

    @cached_property
    def key_parts(self) -> dict[str, str]:
        """A hash of each thing the numbers depend on: see :data:`_KEY_PARTS` and the module docstring."""
        desc = self.base.build().robot.description
        if desc.urdf_path is None:  # a robot from an in-memory model: no file to key the numbers by
            raise StudyError(f"the base scenario's robot {desc.source} has no description file")
        try:
            urdf = Path(desc.urdf_path).read_bytes()
        except OSError as e:
            raise StudyError(f"cannot read the robot description {desc.urdf_path}: {e.strerror}") from e
        return {
            "study spec": _hash(_canonical(self.spec)),
            "base scenario": _hash(_canonical(self.base.spec)),
            "robot description": _hash(_hash(urdf).encode() + b"\0" + _canonical(dict(desc.args))),
            "lapgrasp version": _hash(_lapgrasp_version().encode()),
        }

    @property
    def key(self) -> str:
        """A hash of the study spec, the resolved base scenario, the robot description and lapgrasp's version.

        A results file belongs to one key.
        """
        return _hash("\0".join(f"{k}={v}" for k, v in self.key_parts.items()).encode())

    @cached_property
    def task_space(self) -> bool:
        """Whether the base scenario runs a task-space law (gains per tip axis, task metrics)."""
        return bool(self.base.build().controller.task_frames)

    @property
    def chunk_size(self) -> int:
        """Points per unit of work (``chunk_size``, default 256)."""
        return int(self.spec.get("chunk_size", 256))

    @property
    def band(self) -> float:
        """The rejection band [rad]: the study's ``band``, else the base scenario's."""
        return float(self.spec.get("band", self.base.rejection_band))

    def chunks(self, skip: Iterable[int] = ()) -> list[list[int]]:
        """Point ids still to run, in chunks of ``chunk_size``.

        Args:
            skip: The ids of points already run.
        """
        done = set(skip)
        todo = [int(p) for p in self.points["point"] if int(p) not in done]
        return [todo[i:i + self.chunk_size] for i in range(0, len(todo), self.chunk_size)]


def _axis(name: str, spec: Mapping[str, Any], method: str) -> dict[str, Any]:
    check_keys(f"parameters.{name}", spec, _RANGE, error=StudyError)
    if "values" in spec:
        values = spec["values"]
        if not isinstance(values, list) or not values:
            raise StudyError(f"[parameters] {name}.values must be a non-empty list, got {show(values)}")
        return {"values": [_number(f"{name}.values[{i}]", v) for i, v in enumerate(values)]}
    if "min" not in spec or "max" not in spec:
        raise StudyError(f"[parameters] {name} needs values = [...] or min and max")
    lo, hi = _number(f"{name}.min", spec["min"]), _number(f"{name}.max", spec["max"])
    if not lo < hi:
        raise StudyError(f"[parameters] {name} is an empty range: min = {lo:g} is not below max = {hi:g}")
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise StudyError(f"[parameters] {name}.log must be true or false, got {show(log)}")
    if log and lo <= 0:
        raise StudyError(f"[parameters] {name} is logarithmic, so min must be > 0, got {lo:g}")
    axis = {"min": lo, "max": hi, "log": log}
    if method == "grid":
        count = spec.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise StudyError(f"[parameters] {name} needs count >= 1 on a grid, got {show(count)}")
        axis["count"] = count
    return axis


def _axis_size(axis: Mapping[str, Any]) -> int:
    return len(axis["values"]) if "values" in axis else axis["count"]


def _grid_values(axis: Mapping[str, Any]) -> FloatArray:
    if "values" in axis:
        return np.asarray(axis["values"], dtype=float)
    lo, hi, count = axis["min"], axis["max"], axis["count"]
    return cast("FloatArray", np.geomspace(lo, hi, count) if axis["log"] else np.linspace(lo, hi, count))


def _scale(axis: Mapping[str, Any], u: np.ndarray) -> np.ndarray:
    """Map unit samples ``u`` into the axis (a value list takes the nearest index)."""
    if "values" in axis:
        values = np.asarray(axis["values"], dtype=float)
        return cast("FloatArray", values[np.minimum((u * len(values)).astype(int), len(values) - 1)])
    lo, hi = axis["min"], axis["max"]
    return cast("FloatArray", np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))) if axis["log"] else lo + u * (hi - lo))


def _load_base(spec: Mapping[str, Any]) -> Scenario:
    """The base scenario with the study's overrides; any failure as one StudyError line."""
    name = spec["base"]
    if not isinstance(name, str) or not name:
        raise StudyError(f"base must be a scenario name or file, got {show(name)}")
    top = {k: spec[k] for k in ("duration", "integrator") if k in spec}
    step = "load"
    try:
        base = load_scenario(name)
        step = "apply the study's duration and integrator to"
        return base.with_changes(top=top) if top else base
    except LapgraspError as e:
        raise StudyError(f"base: {e}" if step == "load" else f"{e}") from e
    except (OSError, ValueError, TypeError, KeyError, OverflowError, RecursionError, MemoryError) as e:
        # a scenario file shaped in a way its parser did not foresee: still one line
        raise StudyError(f"base {show(name)}: cannot {step} it ({type(e).__name__}: {first_line(e)})") from e


def from_mapping(spec: Mapping[str, Any], name: str = "study", max_points: int | None = None) -> Study:
    """Validate a study mapping and lay out its points.

    Args:
        spec: The study (as parsed from TOML).
        name: Its name when ``spec`` has none.
        max_points: The most points it may have; checked before any point is laid out.

    Raises:
        StudyError: the first problem found, before anything runs.
    """
    import pandas as pd

    if not isinstance(spec, Mapping):
        raise StudyError(f"a study is a table of keys, got {type(spec).__name__}")
    spec = dict(spec)
    max_points = _integer("max_points", limits.get("max_points") if max_points is None else max_points, 1)
    method, seed = _check_top(spec, max_points)
    axes = _parameter_axes(spec, method)
    count, how = _point_count(spec, axes, method)
    _check_points(count, max_points, _COLUMNS, how)

    base = _load_base(spec)
    robot, controller, reference, disturbance, base_kwargs = base.build()
    task = bool(controller.task_frames)
    task_law = cast("TaskSpaceComputedTorque", controller) if task else None  # a task-space law is one
    joints = list(TASK_AXES) if task else robot.joint_names  # what the gain columns are per
    gain_names = GAINS[:3] if task else GAINS
    payload: Payload | None = base_kwargs.get("payload")
    rcm = task_law is not None and task_law.rcm is not None
    _check_parameters(base, controller, axes, joints=joints, gain_names=gain_names, task=task, rcm=rcm,
                      payload=payload)
    _check_values(axes)
    table = _sample(axes, method, count, seed)
    columns = _columns(table, count, controller, task_law, reference, payload, joints=joints, gain_names=gain_names,
                       rcm=rcm)
    return Study(str(spec.get("name", name)), spec, base, pd.DataFrame(columns), max_points)


def _check_top(spec: Mapping[str, Any], max_points: int) -> tuple[str, int]:
    """Check a study's keys but its parameters; its method and seed."""
    check_keys("study", spec, _TOP, error=StudyError)
    for key in ("name", "description", "integrator"):
        if key in spec and not isinstance(spec[key], str):
            raise StudyError(f"{key} must be a string, got {show(spec[key])}")
    if "name" in spec:
        try:
            plain_name(spec["name"], "name")
        except OutputError as e:
            raise StudyError(f"{e}; a study's name names its outputs") from e
    if "base" not in spec:
        raise StudyError("the study needs base = \"SCENARIO\"")
    method = spec.get("method", "grid")
    if not isinstance(method, str) or method not in METHODS:
        raise StudyError(f"method {show(method)} is unknown; choose one of {', '.join(METHODS)}")
    seed = _integer("seed", spec.get("seed", 0), 0, _SEED_LIMIT - 1, what="from 0 to 2**63 - 1")
    if "chunk_size" in spec:  # a chunk is held in memory whole: it counts toward the point limit
        _integer("chunk_size", spec["chunk_size"], 1, max_points, what=f"from 1 to the point limit, {max_points:,}")
    if "duration" in spec:
        _number("duration", spec["duration"], positive=True)
    if "band" in spec:
        _number("band", spec["band"], positive=True)
    return method, seed


def _parameter_axes(spec: Mapping[str, Any], method: str) -> dict[str, dict[str, Any]]:
    """The study's ``[parameters]``, each axis checked (:func:`_axis`), in the file's order."""
    params = spec.get("parameters", {})
    if not isinstance(params, Mapping):
        raise StudyError(f"[parameters] must be a table of parameters to vary, got {show(params)}")
    if not params:
        raise StudyError("[parameters] must name at least one parameter to vary")
    return {key: _axis(key, value, method) for key, value in params.items()}


def _point_count(spec: Mapping[str, Any], axes: Mapping[str, Mapping[str, Any]], method: str) -> tuple[int, str]:
    """The study's number of points, and how it comes about (for the limit's message)."""
    if method == "grid":
        count = math.prod(_axis_size(axes[k]) for k in axes)
        return count, " x ".join(f"{magnitude(_axis_size(axes[k]))} {k}" for k in axes)
    samples = spec.get("samples")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise StudyError(f"method {method!r} needs samples = N >= 1, got {show(samples)}")
    return samples, "samples"


def _check_parameters(base: Scenario, controller: Controller, axes: Mapping[str, Any], *, joints: list[str],
                      gain_names: tuple[str, ...], task: bool, rcm: bool, payload: Payload | None) -> None:
    """Refuse a parameter the base scenario does not have, or cannot vary."""
    allowed = set(gain_names) | set(SHARED) | set(OPTIONAL) | {f"{g}_{j}" for g in gain_names for j in joints} \
        | (set(RCM_GAINS) if rcm else set())
    if "model" in base.spec["controller"]:
        raise StudyError(f"the base scenario {base.name!r} gives its controller a model "
                         f"({base.spec['controller']['model']}); a study runs the robot's own, scaled per point "
                         "by mismatch: drop [controller] model")
    if "payload_mass" in axes and payload is None:
        raise StudyError(f"the base scenario {base.name!r} has no [payload]: payload_mass needs one")
    adaptive = controller.law_file == "adaptive"
    for key in axes:
        if key not in allowed:
            hint = (" (a task-space base's gains are its tip's, kp_<axis> per axis x, y, z)" if task else
                    " (per-joint gains are kp_<joint>, with joints " + ", ".join(joints) + ")")
            names = ", ".join(gain_names + (RCM_GAINS if rcm else ()) + SHARED + OPTIONAL)
            raise StudyError(f"unknown parameter {show(key)}; allowed: {names}{hint}")
    if not controller.integral and not adaptive and not task and any(k == "ki" or k.startswith("ki_")
                                                                     for k in axes):
        raise StudyError(f"the base controller ({type(controller).__name__}) has no integral action: drop ki")
    if not controller.momentum and any(k == "ko" or k.startswith("ko_") for k in axes):
        raise StudyError(f"the base controller ({type(controller).__name__}) has no observer: drop ko")
    if controller.limit is None and "effort_scale" in axes:
        raise StudyError(f"the base scenario {base.name!r} does not saturate: effort_scale needs "
                         "[controller] saturate = true")


def _check_values(axes: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse negative gains and scales, and scales, frequencies and masses that are not positive."""
    for key, axis in axes.items():
        values = axis["values"] if "values" in axis else [axis["min"], axis["max"]]
        if (key in GAINS or key[:2] in GAINS or key in RCM_GAINS) and min(values) < 0:
            raise StudyError(f"[parameters] {key} has negative gains: gains must be > 0")
        if key in ("disturbance_scale",) and min(values) < 0:
            raise StudyError(f"[parameters] {key} must be >= 0")
        if key in ("mismatch", "amplitude_scale", "omega", "effort_scale", "payload_mass") and min(values) <= 0:
            raise StudyError(f"[parameters] {key} must be > 0")


def _sample(axes: Mapping[str, Mapping[str, Any]], method: str, count: int, seed: int) -> dict[str, FloatArray]:
    """The values of each parameter at every point: on the grid, at random, or by Latin hypercube."""
    names = list(axes)
    if method == "grid":
        mesh = np.meshgrid(*[_grid_values(axes[k]) for k in names], indexing="ij")
        return {k: m.reshape(-1) for k, m in zip(names, mesh, strict=True)}
    if method == "random":
        u = np.random.default_rng(seed).random((count, len(names)))
    else:
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(seed)).random(count)
    return {k: _scale(axes[k], u[:, i]) for i, k in enumerate(names)}


def _columns(table: Mapping[str, FloatArray], count: int, controller: Controller,
             task_law: TaskSpaceComputedTorque | None, reference: Reference, payload: Payload | None, *,
             joints: list[str], gain_names: tuple[str, ...], rcm: bool) -> dict[str, np.ndarray]:
    """The points' table: each parameter per point, a varied one from ``table``, the others the base's."""
    g = task_law.task_gains if task_law is not None else controller.gains
    columns: dict[str, np.ndarray] = {"point": np.arange(count)}
    for gain in gain_names:
        base_values = controller.ko if gain == "ko" else getattr(g, gain)
        for j, joint in enumerate(joints):
            per_joint = table.get(f"{gain}_{joint}", table.get(gain))
            columns[f"{gain}_{joint}"] = per_joint if per_joint is not None else np.full(count, base_values[j])
    if rcm and task_law is not None:
        for key, value in zip(RCM_GAINS, task_law.rcm_gains, strict=True):
            columns[key] = table.get(key, np.full(count, float(value)))
    for key in SHARED:
        default = 1.0
        if key == "omega":
            default = float(getattr(reference, "omega", np.ones(1))[0]) if hasattr(reference, "omega") else 1.0
        columns[key] = table.get(key, np.full(count, default))
    if payload is not None:
        columns["payload_mass"] = table.get("payload_mass", np.full(count, payload.mass))
    return columns


def load_study(name_or_path: str | Path, max_points: int | None = None) -> Study:
    """Load a study by shipped name or from a TOML file.

    Args:
        name_or_path: A shipped study's name (:func:`shipped_studies`) or a study file.
        max_points: The most points it may have (:data:`MAX_POINTS` unless raised).

    Raises:
        StudyError: no such study, a file that is not UTF-8 TOML, or an invalid study; one line.
    """
    text = str(name_or_path)
    path = Path(text)
    try:
        found = path.is_file()
    except (OSError, ValueError):  # a name too long, or with a NUL byte
        found = False
    if not found:
        shipped = shipped_studies()
        if text not in shipped:
            raise StudyError(f"{show(text, 200)}: no such study file or shipped study; shipped: {', '.join(shipped)}")
        path = shipped[text]
    try:
        size = path.stat().st_size
        if size > MAX_STUDY_FILE_BYTES:
            raise StudyError(f"{path}: {size:,} bytes is too large for a study file (at most "
                             f"{MAX_STUDY_FILE_BYTES:,}); is it one?")
        data = path.read_bytes()
    except OSError as e:
        raise StudyError(f"{path}: cannot read: {e.strerror or e}") from e
    try:
        spec = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise StudyError(f"{path}: not UTF-8 text (byte {e.start}); a study file is TOML") from e
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"{path}: not valid TOML: {str(e).splitlines()[0]}") from e
    except RecursionError as e:
        raise StudyError(f"{path}: not a study: its values are nested too deeply to read") from e
    return from_mapping(spec, path.stem, max_points=max_points)


# -- running ---------------------------------------------------------------------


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
                row.update({m: math.nan for m in _metric_names(study)})
                row.update(stable=False, diverged=False, status="failed",
                           reason=f"{type(e).__name__}: {e}".splitlines()[0][:300])
                out.append(row)
            out[-1]["run_time"] = time.perf_counter() - t0
        return out
    per_point = (time.perf_counter() - start) / max(len(rows), 1)
    for row in out:
        row["run_time"] = per_point
    return out


def _metric_names(study: Study) -> tuple[str, ...]:
    """The metric columns of ``study``'s table.

    They are :data:`lapgrasp.batch.METRICS`, and a task-space base's :data:`lapgrasp.loop.TASK_METRICS`.
    """
    from .batch import METRICS
    from .loop import TASK_METRICS

    return METRICS + (TASK_METRICS if study.task_space else ())


def run_rows(study: Study, rows: pd.DataFrame, threads: int) -> list[dict[str, Any]]:
    """Run the points ``rows`` (a table like ``study.points``) as one batch; one result row per point.

    Raises whatever the batch raises; :func:`run_chunk` is the caller that never does.

    Args:
        study: The study.
        rows: The points, a table like ``study.points``.
        threads: Threads for the batch (:func:`lapgrasp.batch.simulate_batch`).
    """
    from .batch import simulate_batch

    robot, controller, reference, disturbance, kwargs = study.base.build()
    task = bool(controller.task_frames)
    joints = TASK_AXES if task else robot.joint_names

    def gains(gain: str) -> FloatArray:
        return cast("FloatArray", rows[[f"{gain}_{j}" for j in joints]].to_numpy(dtype=float).T)  # (n, N), (3, N)

    limit = controller.limit
    saturate = limit is not None
    adaptive = controller.law_file == "adaptive"
    extra: dict[str, Any] = {}
    if adaptive:
        adaptive_law = cast("AdaptiveComputedTorque", controller)  # the adaptive law's class
        extra.update(gamma=adaptive_law.gamma, bound_scale=adaptive_law.bound_scale)
    if task and cast("TaskSpaceComputedTorque", controller).rcm is not None:  # a task-space law is one
        extra.update(rcm_gains=rows[list(RCM_GAINS)].to_numpy(dtype=float).T)
    if kwargs.get("payload") is not None:
        extra.update(payload=kwargs["payload"], payload_mass=rows["payload_mass"].to_numpy(dtype=float))
    result = simulate_batch(  # a task-space law is given whole: its path and trocar are every point's
        robot, controller if task else type(controller), gains("kp"), gains("kd"),
        gains("ki") if controller.integral or adaptive or task else 0.0,
        reference, disturbance, kwargs["duration"], kwargs["dt"],
        disturbance_scale=rows["disturbance_scale"].to_numpy(dtype=float),
        amplitude_scale=rows["amplitude_scale"].to_numpy(dtype=float),
        omega=rows["omega"].to_numpy(dtype=float) if hasattr(reference, "omega") else None,
        mismatch=rows["mismatch"].to_numpy(dtype=float),
        observer_gain=gains("ko") if controller.momentum else None,
        effort_limit=limit[:, None] * rows["effort_scale"].to_numpy(dtype=float)[None, :]
        if limit is not None else None,
        saturate=saturate, anti_windup=controller.anti_windup, tracking_time=controller.tracking_time,
        feedforward=controller.feedforward,
        integrator=kwargs["integrator"], control_dt=kwargs["control_dt"], q0=kwargs["q0"], v0=kwargs["v0"],
        start=kwargs["start"],
        band=study.band, threads=threads, backend=kwargs.get("backend", "compiled"), **extra,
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


def parts_dir(out: str | Path) -> Path:
    """The folder of finished chunks of a sweep into ``out`` still running or interrupted: ``OUT.parts``.

    Args:
        out: The sweep's results table.
    """
    out = Path(out)
    return out.with_name(out.name + ".parts")


def lock_path(out: str | Path) -> Path:
    """The lock file of a sweep into ``out``: ``OUT.lock``.

    Args:
        out: The sweep's results table.
    """
    out = Path(out)
    return out.with_name(out.name + ".lock")


def _ids(ids: Iterable[int], limit: int = 5) -> str:
    ids = sorted(int(i) for i in ids)
    return ", ".join(map(str, ids[:limit])) + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


class _Store:
    """The files of a sweep into ``out``: see the module docstring."""

    def __init__(self, out: Path, study: Study) -> None:
        import pyarrow as pa

        self.out, self.study = out, study
        self.parts, self.lock = parts_dir(out), lock_path(out)
        self.meta = {
            b"lapgrasp_study_key": study.key.encode(),
            b"lapgrasp_key_parts": json.dumps(study.key_parts).encode(),
            b"lapgrasp_version": _lapgrasp_version().encode(),
            b"lapgrasp_study": json.dumps(study.spec).encode(),
            b"lapgrasp_study_name": study.name.encode(),
        }
        params = [c for c in study.points.columns if c != "point"]
        self.params = params
        self.schema = pa.schema(
            [("point", pa.int64())] + [(c, pa.float64()) for c in params]
            + [(m, pa.float64()) for m in _metric_names(study)]
            + [("stable", pa.bool_()), ("diverged", pa.bool_()), ("status", pa.string()), ("reason", pa.string()),
               ("run_time", pa.float64())],
            metadata=self.meta)
        self.tables: list[Any] = []  # pyarrow Tables of the finished rows: OUT's, then each chunk's
        self.pending = False  # finished rows that OUT does not hold yet

    # the lock

    def acquire(self) -> BaseFileLock:
        """Take the sweep's lock (``OUT.lock``) or refuse at once; the lock, to release."""
        from filelock import FileLock, Timeout

        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            lock = FileLock(str(self.lock), timeout=0)
            lock.acquire()
        except Timeout:
            raise StudyError(f"{self.out} is being written by another sweep (lock {self.lock}); wait for it or "
                             "choose another --out") from None
        except OSError as e:
            raise StudyError(f"cannot write beside {self.out}: {e.strerror or e}") from e
        return lock

    # reading what is there

    def _refuse(self, what: str) -> StudyError:
        also = f" and {self.parts}" if self.parts.exists() else ""
        return StudyError(f"{self.out}: {what}; choose another --out or delete it{also} to start again")

    def _read(self, path: Path) -> Any:  # a pyarrow Table
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except Exception as e:  # noqa: BLE001 - any unreadable file
            hint = "delete it to run its chunk again" if path.parent == self.parts else \
                "move it away or choose another --out"
            raise StudyError(f"{path}: not a readable Parquet file ({first_line(e)}); {hint}") from e
        self._check_key(table.schema.metadata or {})
        names = set(table.schema.names)
        if names != set(self.schema.names):
            missing, extra = sorted(set(self.schema.names) - names), sorted(names - set(self.schema.names))
            raise self._refuse(f"{path.name} does not have this study's columns (missing: {', '.join(missing) or '-'}"
                               f"; extra: {', '.join(extra) or '-'})")
        try:
            return table.select(self.schema.names).cast(self.schema)
        except Exception as e:  # noqa: BLE001 - pyarrow's cast errors
            raise self._refuse(f"{path.name} has columns of other types ({first_line(e)})") from e

    def _check_key(self, meta: Mapping[bytes, bytes]) -> None:
        key = meta.get(b"lapgrasp_study_key", b"").decode(errors="replace")
        if key == self.study.key:
            return
        try:
            old = json.loads(meta[b"lapgrasp_key_parts"])
            if not isinstance(old, dict):
                raise TypeError
        except (KeyError, ValueError, TypeError):
            raise self._refuse("it holds the results of another study (or of this one before lapgrasp recorded "
                               "what a table was made from)") from None
        new = self.study.key_parts
        changed = [k for k in _KEY_PARTS if old.get(k) != new[k]]
        if not changed:
            raise self._refuse("it holds the results of another study")
        version = meta.get(b"lapgrasp_version", b"?").decode(errors="replace")
        labels = {"study spec": "the study spec", "base scenario": f"the base scenario {self.study.base.name!r}",
                  "robot description": "the robot description",
                  "lapgrasp version": f"the lapgrasp version ({' '.join(version.split())[:30]} then, "
                                      f"{_lapgrasp_version()} now)"}
        said = [labels[k] for k in changed]
        text = said[0] if len(said) == 1 else ", ".join(said[:-1]) + " and " + said[-1]
        same = [k for k in _KEY_PARTS if k not in changed]
        raise StudyError(f"{self.out}: {text} changed since this table was started"
                         + (f" ({', '.join(same)} unchanged)" if same else "")
                         + "; choose another --out or delete it"
                         + (f" and {self.parts}" if self.parts.exists() else "") + " to start again")

    def _clean(self) -> None:
        """Remove the temporary files of writes that a kill interrupted (the lock is held: no one else writes)."""
        leftovers = list(self.out.parent.glob(f".{self.out.name}.*.tmp{self.out.suffix}"))
        if self.parts.is_dir():
            leftovers += self.parts.glob(".chunk-*.tmp.parquet")
        for path in leftovers:
            path.unlink(missing_ok=True)

    def load(self) -> set[int]:
        """Read OUT and the finished chunks, check they belong to the study; the finished point ids."""
        import pandas as pd

        if self.out.is_dir():
            raise StudyError(f"--out {self.out} is a folder; give the path of the table (a .parquet file)")
        if self.parts.exists() and not self.parts.is_dir():
            raise StudyError(f"{self.parts} is a file, where this sweep keeps its finished chunks; move it away")
        self._clean()
        tables = []
        out_frame = None
        if self.out.exists():
            tables.append(self._read(self.out))
            out_frame = tables[0].to_pandas().set_index("point")
        for path in sorted(self.parts.glob("chunk-*.parquet")) if self.parts.is_dir() else ():
            table = self._read(path)
            if out_frame is not None and len(table):
                frame = table.to_pandas().set_index("point")
                if frame.index.isin(out_frame.index).all() and out_frame.loc[frame.index].equals(frame):
                    continue  # a chunk OUT holds: a kill came after OUT was written, before the parts went
            tables.append(table)
            self.pending = True
        if self.parts.is_dir() and not self.pending:
            shutil.rmtree(self.parts, ignore_errors=True)
        if not tables:
            return set()
        rows = pd.concat([t.select(["point", *self.params]).to_pandas() for t in tables], ignore_index=True)
        self._check_rows(rows)
        self.tables = tables
        return set(rows["point"].tolist())

    def _check_rows(self, rows: pd.DataFrame) -> None:
        ids = rows["point"].to_numpy()
        count = len(self.study.points)
        values, counts = np.unique(ids, return_counts=True)
        repeated = values[counts > 1]
        outside = ids[(ids < 0) | (ids >= count)]
        inside = rows[(ids >= 0) & (ids < count)]
        expected = self.study.points.set_index("point").loc[inside["point"], self.params].to_numpy()
        differ = inside["point"].to_numpy()[np.any(inside[self.params].to_numpy() != expected, axis=1)]
        problems = []
        if outside.size or differ.size:
            kinds = []
            if outside.size:
                kinds.append(f"{outside.size} with point ids the study does not have ({_ids(outside)})")
            if differ.size:
                kinds.append(f"{differ.size} whose parameters differ from the study's points ({_ids(differ)})")
            problems.append(f"{outside.size + differ.size} rows are not points of this study: " + "; ".join(kinds))
        if repeated.size:
            problems.append(f"{repeated.size} point ids appear more than once ({_ids(repeated)})")
        if problems:
            raise self._refuse("; ".join(problems))

    # writing

    def add(self, rows: list[dict[str, Any]]) -> None:
        """Write a finished chunk into ``OUT.parts``, atomically: its cost depends on the chunk alone."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(rows, schema=self.schema)
        first = min(int(r["point"]) for r in rows)
        self.parts.mkdir(parents=True, exist_ok=True)
        atomic_write(self.parts / f"chunk-{first:08d}.parquet", lambda tmp: pq.write_table(table, tmp))
        self.tables.append(table)
        self.pending = True

    def finish(self) -> pd.DataFrame:
        """Write OUT (if it lacks rows), remove ``OUT.parts``; the table as a pandas DataFrame."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.tables:
            return self.schema.empty_table().to_pandas()
        table = pa.concat_tables(self.tables).sort_by("point").replace_schema_metadata(self.meta)
        if self.pending or not self.out.exists():
            atomic_write(self.out, lambda tmp: pq.write_table(table, tmp))
            self.pending = False
        shutil.rmtree(self.parts, ignore_errors=True)
        return table.to_pandas()


# -- executors -------------------------------------------------------------------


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
        raise StudyError(f"--scheduler {show(address)} is not a Dask scheduler address; give tcp://HOST:PORT "
                         "(or tls://HOST:PORT), PORT from 1 to 65535")
    return address


def _identify(address: str, timeout: float) -> Any:
    """What the server at ``address`` says it is (Dask's ``identity`` call), within about ``timeout`` seconds.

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
        args = Security().get_connection_args("client")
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


def _connect(scheduler: str, timeout: float = SCHEDULER_TIMEOUT) -> Client:
    """A Client of the Dask scheduler at ``scheduler``, or a one-line StudyError within ``timeout`` s."""
    from distributed import Client

    start = time.monotonic()
    probe = timeout - 3.0
    try:
        reply = _identify(scheduler, probe)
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
        return Client(
            scheduler, timeout=max(timeout - (time.monotonic() - start), 1.0))  # the default client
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


def _run_processes(chunks: list[list[int]], spec: dict[str, Any], threads: int, study: Study, workers: int,
                   collect: Callable[[list[dict[str, Any]]], None]) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawned, not forked: numba's worker threads do not survive a fork of a process that has started them
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint, mp_context=_spawn())
    futures = []
    try:
        futures = [pool.submit(run_chunk, spec, ids, threads, study.max_points, study.key, study.name)
                   for ids in chunks]
        collected: set[Future[list[dict[str, Any]]]] = set()
        try:
            for future in as_completed(futures):
                collected.add(future)
                collect(future.result())
        except KeyboardInterrupt:
            for future in futures:  # keep the chunks that finished meanwhile: a write each, milliseconds
                if future not in collected and future.done() and not future.cancelled() \
                        and future.exception() is None:
                    collect(future.result())
            raise
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel a process pool's pending work and stop its workers now: a chunk in flight may take minutes."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # terminate_workers() is 3.14's
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(2.0)


def run_study(
    study: Study,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    dask_local: int | None = None,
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
        dask_local: Start a Dask LocalCluster of this many workers on 127.0.0.1 (capped as ``workers``).
        threads: Threads for Pinocchio per chunk (default: 2 in this process, 1 in workers).
        progress: Show a progress bar with an ETA (tqdm) on standard error.
        on_chunk: Called with the number of finished chunks after each one is written.

    Raises:
        StudyError: a results file of another study, a sweep already writing ``out``, an
            unreachable scheduler or one that is not a Dask scheduler, bad options.
        KeyboardInterrupt: Ctrl-C; pending chunks are cancelled, workers stopped, finished chunks kept.
    """
    out = Path(out)
    if sum(x is not None for x in (workers, scheduler, dask_local)) > 1:
        raise StudyError("choose one of --workers, --scheduler and --dask-local")
    for label, value in (("workers", workers), ("dask_local", dask_local), ("threads", threads)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise StudyError(f"{label} must be >= 1, got {show(value)}")
    require("pyarrow", "studies", "a study's results table")
    if progress:
        require("tqdm", "studies", "the sweep's progress bar")
    if scheduler is not None or dask_local is not None:
        require("distributed", "studies", "a Dask executor")
    client = _connect(check_scheduler(scheduler)) if scheduler is not None else None  # before writing anything
    try:
        store = _Store(out, study)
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


def _execute(study: Study, store: _Store, chunks: list[list[int]], *, workers: int | None, client: Client | None,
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
            from distributed import Client, LocalCluster

            cluster = LocalCluster(
                n_workers=worker_count(dask_local, len(chunks)), threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=None)
            client = Client(cluster.scheduler_address,
                            timeout=SCHEDULER_TIMEOUT)  # ours: no probe needed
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
            cluster.close(timeout=2)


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
