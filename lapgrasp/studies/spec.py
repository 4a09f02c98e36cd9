"""A study's file: its schema, its parameters and their sampling into points (:class:`Study`)."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .. import _version, limits
from .._io import finite_number, first_line, magnitude, plain_name, read_toml, show
from ..exceptions import LapgraspError, OutputError, StudyError
from ..scenarios import Scenario, load_scenario
from ..schema import check_keys

if TYPE_CHECKING:  # pragma: no cover


    from .._typing import FloatArray
    from ..controllers.base import Controller
    from ..model import Robot
    from ..parameters import Payload
    from ..references import Reference



STUDY_DIR = Path(__file__).resolve().parent
METHODS = ("grid", "random", "lhs")
#: What a study may vary beside its law's keys: the setup's parameters, each a column of every study but
#: ``payload_mass`` (a column only when the base has a ``[payload]``), and what each is.
SETUP = {
    "disturbance_scale": "the base disturbance x this",
    "amplitude_scale": "the base sinusoid's amplitude x this",
    "omega": "the base sinusoid's frequency [rad/s]",
    "effort_scale": "the effort limits x this (bases that saturate)",
    "payload_mass": "the payload's mass [kg] (bases with a [payload])",
}
_TOP = {"name", "description", "base", "method", "samples", "seed", "chunk_size", "duration", "integrator", "band",
        "parameters"}
_RANGE = {"values", "min", "max", "count", "log"}

#: Points a study may have by default (about 0.1 GB of tables at this size); the limit in force is
#: ``lapgrasp.limits.get("max_points")``, raised by ``max_points=``, ``--max-points`` or ``LAPGRASP_MAX_POINTS``.
MAX_POINTS = limits.DEFAULTS["max_points"]
#: A study file is a few hundred bytes; anything past this is not one.
MAX_STUDY_FILE_BYTES = 1 << 20
#: Rough memory of one point's rows (its parameters, its results, and their copies) [bytes per column].
_BYTES_PER_CELL = 8 * 3
#: Columns of a two-joint study's table (point, 6 gains, 4 others, 7 metrics, 5 more), for the estimate.
_COLUMNS = 23
_SEED_LIMIT = 2 ** 63
KEY_PARTS = ("study spec", "base scenario", "robot description", "lapgrasp version")

#: Columns of the results table, after the point id and its parameters.
COLUMNS = {
    "point": "the point's index in the study",
    "<key>, <key>_<entry>": "every key the base's law varies per point (Controller.point_keys: its gains, "
                            "observer gain, filter time, model_scale, ...), one column per joint (<key>_<joint>), "
                            "world axis (<key>_x) or named entry (rcm_gains_kp): what the point ran with",
    "disturbance_scale, amplitude_scale, omega, effort_scale": "the point's setup parameters",
    "payload_mass": "the payload's mass [kg] (bases with a [payload] only)",
    "rms_error, max_error, error_after_settling": "[rad], over all joints",
    "rejection_time": "[s] from the base's event (a grasp, a step's onset; else the start) to entering the band "
                      "for good, within it through the run's last quarter (DEFAULT_HOLD); inf if not settled",
    "control_energy": "int |u|^2 dt [N^2 m^2 s]",
    "feedback_energy": "int |u - u_ff|^2 dt [N^2 m^2 s], u_ff the torque of exact tracking",
    "peak_torque": "[N m]",
    "saturated_fraction": "fraction of samples with a command at its limit",
    "tip_rms_error, tip_max_error, tip_error_after_settling, rcm_rms_error, rcm_max_error":
        "a task-space base's tip error |x_d - x| and RCM error [m], measured on the plant as the loop runs",
    "stable": "every error loop the law closes decays on the nominal model (Controller.stable: Routh-Hurwitz)",
    "diverged": "the state became non-finite",
    "status": "ok, diverged or failed",
    "reason": "why a point failed or diverged",
    "run_time": "[s] of computation for the point (its chunk's time over its size)",
}


def parameters() -> dict[str, str]:
    """Every parameter a study may vary, with what it is: each law's point keys (by the laws found) and :data:`SETUP`.

    A base's law decides which of them it takes (:func:`law_columns`).
    """
    from ..controllers.registry import CONTROLLERS

    meanings: dict[str, dict[str, list[str]]] = {}  # key -> what it is -> the laws it is that in
    for law in CONTROLLERS.values():
        for key, spec in law.point_keys().items():
            what = spec.doc + (f" [{spec.unit}]" if spec.unit else "")
            meanings.setdefault(key, {}).setdefault(what, []).append(str(law.TOML_TYPE))
    out = {key: "; ".join(f"{what} ({', '.join(laws)})" for what, laws in by.items())
           for key, by in meanings.items()}
    return out | SETUP


def law_columns(controller: Controller) -> dict[str, list[str]]:
    """The table's columns of each key the law varies per point: ``<key>_<entry>`` per entry, else ``<key>``.

    Args:
        controller: The base's controller.
    """
    return {key: [f"{key}_{e}" for e in controller.entries(key)] or [key] for key in controller.point_keys()}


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
    named = {key: dict(axis, description=doc) for key, doc in parameters().items()}
    keys = "|".join(k for k in named if k not in SETUP)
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
                           "patternProperties": {f"^({keys})_.+$": axis}, "additionalProperties": False},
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



def lapgrasp_version() -> str:
    """The version of lapgrasp that runs, read at each call (a study's key and its table's metadata hold it)."""
    return _version.__version__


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
        """A hash of each thing the numbers depend on: see :data:`KEY_PARTS` and the module docstring."""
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
            "lapgrasp version": _hash(lapgrasp_version().encode()),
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
    payload: Payload | None = base_kwargs.get("payload")
    _check_parameters(base, controller, axes, payload=payload)
    _check_values(robot, controller, axes)
    table = _sample(axes, method, count, seed)
    columns = _columns(table, count, base, controller, reference, payload)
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


def _check_parameters(base: Scenario, controller: Controller, axes: Mapping[str, Any], *,
                      payload: Payload | None) -> None:
    """Refuse a parameter the base scenario does not have, or cannot vary."""
    columns = law_columns(controller)
    allowed = set(columns) | {c for cs in columns.values() for c in cs} | set(SETUP)
    if "model" in base.spec["controller"]:
        raise StudyError(f"the base scenario {base.name!r} gives its controller a model "
                         f"({base.spec['controller']['model']}); a study runs the robot's own, scaled per point "
                         "by model_scale: drop [controller] model")
    if "payload_mass" in axes and payload is None:
        raise StudyError(f"the base scenario {base.name!r} has no [payload]: payload_mass needs one")
    for key in axes:
        if key not in allowed:
            per_entry = [f"{k}_{columns[k][0].removeprefix(k + '_')}" for k in columns if columns[k] != [k]]
            raise StudyError(f"unknown parameter {show(key)} for the base's {controller.TOML_TYPE!r}; allowed: "
                             f"{', '.join([*columns, *SETUP])} (one entry: " + ", ".join(per_entry[:3])
                             + ", ...)")
    if controller.limit is None and "effort_scale" in axes:
        raise StudyError(f"the base scenario {base.name!r} does not saturate: effort_scale needs "
                         "[controller] saturate = true")


def _check_values(robot: Robot, controller: Controller, axes: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse values the law or the setup refuses, each value of each axis tried on its own, before any point runs.

    A law's key is tried by the law itself (:meth:`~lapgrasp.controllers.Controller.at_point`, the base's values
    elsewhere); combinations (Routh-Hurwitz across gains) are what a study explores, and are reported, not refused.
    """
    columns = law_columns(controller)
    owner = {c: k for k, cs in columns.items() for c in cs} | {k: k for k in columns}
    base_values = controller.point_values()
    for name, axis in axes.items():
        values = sorted(set(axis["values"] if "values" in axis else [axis["min"], axis["max"]]))
        if name in SETUP:
            if (min(values) < 0) if name == "disturbance_scale" else (min(values) <= 0):
                raise StudyError(f"[parameters] {name} must be {'>= 0' if name == 'disturbance_scale' else '> 0'}")
            continue
        key = owner[name]
        if key == "model_scale":
            if min(values) <= 0:
                raise StudyError("[parameters] model_scale must be > 0")
            continue
        for value in values:
            point = base_values[key].copy()
            if name == key:
                point[:] = value
            else:
                point[columns[key].index(name)] = value
            try:
                controller.at_point(controller.robot, {key: point if controller.entries(key) else value})
            except LapgraspError as e:
                raise StudyError(f"[parameters] {name} = {value:g}: {e}") from e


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


def _columns(table: Mapping[str, FloatArray], count: int, base: Scenario, controller: Controller,
             reference: Reference, payload: Payload | None) -> dict[str, np.ndarray]:
    """The points' table: each parameter per point, a varied one from ``table``, the others the base's."""
    columns: dict[str, np.ndarray] = {"point": np.arange(count)}
    values = controller.point_values()
    values["model_scale"] = np.array([float(base.spec["controller"].get("model_scale", 1.0))])
    for key, names in law_columns(controller).items():
        for j, column in enumerate(names):
            given = table.get(column, table.get(key))
            columns[column] = given if given is not None else np.full(count, values[key][j])
    for key in SETUP:
        if key == "payload_mass":
            if payload is not None:
                columns[key] = table.get(key, np.full(count, payload.mass))
            continue
        default = 1.0
        if key == "omega":
            default = float(getattr(reference, "omega", np.ones(1))[0]) if hasattr(reference, "omega") else 1.0
        columns[key] = table.get(key, np.full(count, default))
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
    spec = read_toml(path, what="study file", max_bytes=MAX_STUDY_FILE_BYTES, error=StudyError)
    return from_mapping(spec, path.stem, max_points=max_points)


# -- running ---------------------------------------------------------------------

def metric_names(study: Study) -> tuple[str, ...]:
    """The metric columns of ``study``'s table.

    They are :data:`lapgrasp.batch.METRICS`, and a task-space base's :data:`lapgrasp.loop.TASK_METRICS`.

    Args:
        study: The study.
    """
    from ..batch import METRICS
    from ..loop import TASK_METRICS

    return METRICS + (TASK_METRICS if study.task_space else ())
