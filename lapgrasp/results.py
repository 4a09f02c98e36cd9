"""The result of a closed-loop simulation: arrays, metrics, tables and plots."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import InitVar, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .exceptions import LapgraspError, LimitExceeded
from .plots import plot_result

#: The formats a run is saved in (:meth:`SimulationResult.save`).
RUN_FORMATS = ("csv", "parquet")

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from matplotlib.figure import Figure

    from ._typing import FloatArray
    from .model import Robot

#: The one default band [rad] within which the error counts as rejected (the rejection time), 0.01 rad
#: (0.57 deg; the paper's transients are tenths of a radian): ``metrics()``, scenario tables, the paper's table
#: and claims, studies and the tuning page use it unless a scenario (``rejection_band``) or a study (``band``)
#: sets its own, and each table says which it used.
DEFAULT_BAND = 0.01
#: The one default hold: the rejection time counts only if the error then stays within the band to the end of
#: the run through at least its last quarter (a fraction of the run: 7.5 s of the paper's 30 s runs, 2.5 s of a
#: 10 s study), else the run is "not settled" (``inf``). The last quarter is the window "error after settling"
#: reads, so by default a rejection time is finite exactly when that error is within the band (an event
#: before the last quarter allowing); it is longer than a period of the paper's reference (2 pi s), so a dip of
#: a periodic residual into the band is not taken for settling; and a fraction judges a 1.5 s step and a
#: 60 s grasp alike. Definition: :func:`lapgrasp.loop.rejection_times`.
DEFAULT_HOLD = 0.25


@dataclass(frozen=True, eq=False)  # equality is the mapping's: a RunInfo equals the dict of its entries
class RunInfo(Mapping[str, Any]):
    """What ran, typed: the robot, the controller, the integrator, the scenario; and any other entries (``extra``).

    It reads as the mapping it was (``info["controller"]``, ``info.get("rcm")``, ``"rcm" in
    info``, ``dict(info)``, equal to the dict of its entries), holding the keys that are set or were given
    (``None`` included), and it is what a run's JSON sidecar stores.

    Attributes:
        robot: The robot description's source.
        robot_args: Its xacro arguments.
        q_locked: The locked joints' positions.
        joints: The simulated joints.
        controller: The controller's description.
        integrator: ``"rk4"`` or ``"euler"``.
        control_dt: The sampled controller's period [s] (``None``: continuous).
        tip_frame: The recorded tip's frame.
        disturbance_bound: A bound of ``|d|`` [N m, or N for a tool force].
        disturbance_frame: A tool force's frame.
        payload: The grasped payload, as a table.
        scenario, description, rejection_band: The scenario's name, description and band [rad].
        event: What the rejection time counts from (``"payload grasp"``, ``"disturbance onset"``); ``None``
            (unset): the start of the run.
        event_time: When it happens [s], on the sample grid.
        task_space: A task-space run.
        rcm: Its trocar [m].
        entry: The abdominal wall's normal, into the body.
        simulation_dt: A run saved at a record rate: the step [s] it ran at (its file's ``dt`` is the record's).
        metrics: A run saved at a record rate: its metrics over every step (:meth:`SimulationResult.metrics`,
            the defaults), which its rows alone cannot give.
        extra: Every other entry.
        given: The typed entries that were given, ``None`` values included.
    """

    robot: str | None = None
    robot_args: dict[str, Any] | None = None
    q_locked: list[float] | None = None
    joints: list[str] | None = None
    controller: str | None = None
    integrator: str | None = None
    control_dt: float | None = None
    tip_frame: str | None = None
    disturbance_bound: float | None = None
    disturbance_frame: str | None = None
    payload: dict[str, Any] | None = None
    scenario: str | None = None
    description: str | None = None
    rejection_band: float | None = None
    event: str | None = None
    event_time: float | None = None
    task_space: bool | None = None
    rcm: list[float] | None = None
    entry: list[float] | None = None
    simulation_dt: float | None = None
    metrics: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    #: The typed entries that were given, ``None`` values included (an unset one is absent from the mapping).
    given: frozenset[str] = field(default=frozenset(), repr=False)

    @classmethod
    def of(cls, value: Mapping[str, Any] | RunInfo | None) -> RunInfo:
        """``value`` as a RunInfo: its known keys typed, the others in ``extra``.

        Args:
            value: A run's info as a mapping (a sidecar's, a caller's), a RunInfo (returned as it is) or ``None``.
        """
        if isinstance(value, RunInfo):
            return value
        known = {f.name for f in fields(cls)} - {"extra", "given"}
        items = dict(value or {})
        typed = {k: v for k, v in items.items() if k in known}
        return cls(**typed, extra={k: v for k, v in items.items() if k not in known}, given=frozenset(typed))

    def _items(self) -> dict[str, Any]:
        own = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("extra", "given")}
        return {k: v for k, v in own.items() if v is not None or k in self.given} | self.extra

    def __getitem__(self, key: str) -> Any:
        items = self._items()
        if key not in items:
            raise KeyError(key)
        return items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items())

    def __len__(self) -> int:
        return len(self._items())

    def __or__(self, other: Mapping[str, Any]) -> dict[str, Any]:
        return self._items() | dict(other)

    def __ror__(self, other: Mapping[str, Any]) -> dict[str, Any]:
        return dict(other) | self._items()


@dataclass(frozen=True)
class SimulationResult:
    """Sampled trajectories of one run, at the plant's steps: frozen.

    :meth:`with_changes` makes a changed copy; the arrays themselves are the caller's to leave alone.

    Unpacks as ``t, q = result`` (python-control's convention).

    Attributes:
        t: Times [s], shape ``(T,)``.
        q, v, a: Position [rad], velocity [rad/s], acceleration [rad/s^2], ``(T, n)``.
        tau: Torque the actuators applied (after saturation) [N m], ``(T, n)``.
        q_ref, v_ref, a_ref: Reference position, velocity, acceleration, ``(T, n)``.
        error: ``q_ref - q`` [rad], ``(T, n)``.
        disturbance: Torque ``d`` acting on the plant [N m], ``(T, n)``.
        z: The controller's internal state (its integral), ``(T, nz)``.
        saturated: Whether each joint's command was at its limit, ``(T, n)``.
        joint_names: Names of the controlled joints.
        dt: Plant step [s].
        info: What ran (:class:`RunInfo`: robot, controller, integrator, control period, scenario...); a
            mapping given is read into it.
        completed: False when the run stopped early (see ``message``).
        message: Why it stopped early (empty for a completed run).
        effort_limit: The limits [N m] the controller saturated at (``None``: it did not).
        robot: The plant.
        controller_robot: The controller's model. Both are
            used to compute :attr:`tip`, :attr:`tip_ref` and :attr:`tau_ff`
            on first use, off the simulation loop.
        exact_tracking_torque: :attr:`tau_ff` as the loop computed it (``simulate`` passes it; without it,
            ``tau_ff`` is computed from the reference on first use).
        rcm_error: The distance [m] from the trocar to the instrument axis, ``(T,)``, for a run with a
            remote centre of motion (:mod:`lapgrasp.trocar`); else ``None``.
        plant_state: The plant components' state (:mod:`lapgrasp.plant`), ``(T, nx)``; ``(T, 0)`` or ``None``
            without components that have one.
        plant_state_names: Its columns' names, ``<component>.<state>``.

    A task-space run's :attr:`tip_ref` is its task path; another run's is the tip along the joint reference.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    error: np.ndarray
    disturbance: np.ndarray
    z: np.ndarray
    saturated: np.ndarray
    joint_names: list[str]
    dt: float
    info: RunInfo = field(default_factory=RunInfo)
    completed: bool = True
    message: str = ""
    robot: Robot | None = field(default=None, repr=False)
    controller_robot: Robot | None = field(default=None, repr=False)
    effort_limit: np.ndarray | None = field(default=None, repr=False)
    rcm_error: np.ndarray | None = field(default=None, repr=False)
    plant_state: np.ndarray | None = field(default=None, repr=False)
    plant_state_names: tuple[str, ...] = ()
    exact_tracking_torque: InitVar[np.ndarray | None] = None

    def __post_init__(self, exact_tracking_torque: np.ndarray | None) -> None:
        object.__setattr__(self, "info", RunInfo.of(self.info))  # a mapping given is read into its types
        if exact_tracking_torque is not None:
            self.__dict__["tau_ff"] = exact_tracking_torque  # where cached_property keeps its value

    @cached_property
    def tip(self) -> np.ndarray:
        """Position [m] of the tip frame (``info["tip_frame"]``) along the run, ``(T, 3)``."""
        return self._frame_positions(self.q)

    @cached_property
    def tip_ref(self) -> np.ndarray:
        """Position [m] of the tip frame along the reference, ``(T, 3)``."""
        return self._frame_positions(self.q_ref)

    @cached_property
    def tau_ff(self) -> np.ndarray:
        """``rnea(q_ref, v_ref, a_ref)`` on the controller's model [N m], ``(T, n)``.

        The torque that tracks the reference exactly without disturbance, so that
        ``tau - tau_ff`` is what feedback and disturbance rejection cost.
        """
        robot = self.controller_robot or self.robot
        if robot is None:
            raise LapgraspError("this result has no robot to compute tau_ff with")
        return np.array([robot.rnea(q, v, a) for q, v, a in zip(self.q_ref, self.v_ref, self.a_ref, strict=True)])

    @property
    def torque_limit(self) -> np.ndarray | None:
        """The limits [N m] its torques are judged against, ``(n,)``: :attr:`effort_limit`, else the robot's.

        ``None`` when the run saturated at none and has no robot.
        """
        if self.effort_limit is not None:
            return np.asarray(self.effort_limit, dtype=float)
        return None if self.robot is None else np.asarray(self.robot.effort_limit, dtype=float)

    def torque_fraction(self) -> np.ndarray:
        """Each joint's peak ``|tau_j|`` over its limit (:attr:`torque_limit`), ``(n,)``.

        ``nan`` for a joint without a finite positive limit, or for every joint when the run has no limits.
        """
        limit = self.torque_limit
        if limit is None or not self.t.size:
            return np.full(len(self.joint_names), math.nan)
        usable = np.isfinite(limit) & (limit > 0)
        return cast("FloatArray", np.where(usable, np.max(np.abs(self.tau), axis=0) / np.where(usable, limit, 1.0),
                                           math.nan))

    def _frame_positions(self, qs: np.ndarray) -> np.ndarray:
        if self.robot is None:
            raise LapgraspError("this result has no robot to compute frame positions with")
        return self.robot.frame_positions(qs, self.info.get("tip_frame", "tip"))

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.t, self.q))

    #: What the values computed on first use (or given by the run) depend on, for :meth:`with_changes`.
    _CACHED = {"tau_ff": ("q_ref", "v_ref", "a_ref", "robot", "controller_robot"), "tip": ("q", "robot", "info"),
               "tip_ref": ("q_ref", "robot", "info")}

    def with_changes(self, **changes: Any) -> SimulationResult:
        """A copy with ``changes`` (as :func:`dataclasses.replace`), keeping what the run computed.

        What the run computed (``tau_ff`` from the loop, a task-space run's tip paths) is kept unless a change
        touches what it depends on; so are a saved run's full-rate metrics (``info.metrics``), unless a change
        touches its samples.

        Args:
            changes: New values of fields, by name.
        """
        samples = {"t", "q", "v", "a", "tau", "q_ref", "v_ref", "a_ref", "error", "disturbance", "effort_limit",
                   "rcm_error", "dt"}
        if self.info.metrics is not None and samples & set(changes) and "info" not in changes:
            changes = {**changes, "info": {k: v for k, v in self.info.items() if k != "metrics"}}
        new = replace(self, **changes)
        for name, inputs in self._CACHED.items():
            if name in self.__dict__ and not set(inputs) & set(changes):
                new.__dict__[name] = self.__dict__[name]  # where cached_property keeps its value
        return new

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    # -- metrics -------------------------------------------------------------

    def error_norm(self) -> np.ndarray:
        """``max_j |e_j(t)|`` [rad], shape ``(T,)``."""
        return cast("FloatArray", np.max(np.abs(self.error), axis=1))

    def rms_error(self) -> np.ndarray:
        """RMS of the error over time, per joint [rad]."""
        return cast("FloatArray", np.sqrt(np.mean(self.error**2, axis=0)))

    def max_error(self) -> float:
        """Largest error of any joint at any time [rad]."""
        return self.metrics()["max_error"]

    def error_after(self, t_settle: float) -> float:
        """Largest error of any joint from ``t_settle`` [s] on [rad] (0 if no sample is that late).

        Args:
            t_settle: From when [s].
        """
        return self.metrics(t_settle=t_settle)["error_after_settling"]

    def rejection_time(self, band: float = DEFAULT_BAND, hold: float = DEFAULT_HOLD) -> float:
        """Time [s] from the run's event to when every joint's error enters ``band`` [rad] for good.

        For good: it stays within the band from then to the end, through at least the last ``hold`` of the
        run; ``inf`` (not settled) otherwise (:func:`lapgrasp.loop.rejection_times`). The event is
        ``info["event"]`` at ``info["event_time"]``: a payload's grasp or a step disturbance's onset, else the
        start of the run.

        Args:
            band: The band [rad].
            hold: The fraction of the run at its end the error must stay within the band through.
        """
        return self.metrics(band=band, hold=hold)["rejection_time"]

    def control_energy(self) -> float:
        """``int |u|^2 dt`` [N^2 m^2 s] (trapezoidal rule)."""
        return self.metrics()["control_energy"]

    def feedback_energy(self) -> float:
        """``int |u - u_ff|^2 dt`` [N^2 m^2 s]: the energy spent beyond exact tracking."""
        return self.metrics()["feedback_energy"]

    def peak_torque(self) -> float:
        """Largest ``|u_j|`` [N m]."""
        return self.metrics()["peak_torque"]

    def saturated_fraction(self) -> float:
        """Fraction of samples at which any joint's command was at its limit."""
        return self.metrics()["saturated_fraction"]

    def metrics(self, band: float = DEFAULT_BAND, t_settle: float | None = None,
                hold: float = DEFAULT_HOLD) -> dict[str, float]:
        """The scalar metrics of the run, by the arithmetic the closed loop streams for studies.

        That is :func:`lapgrasp.loop.core.metrics_sample`, one definition for one run or N.

        A task-space run (``info["task_space"]``) adds :data:`lapgrasp.loop.TASK_METRICS`: the tip error
        ``|x_d - x|`` and the RCM error [m], RMS, max and (the tip's) max after settling.

        Args:
            band: Band [rad] for the rejection time.
            t_settle: From when the error counts as settled [s]; default: the
                last quarter of the run.
            hold: The fraction of the run at its end the error must stay within the band through for a
                finite rejection time (:meth:`rejection_time`).

        A run read back from a file saved at a record rate (:meth:`save`) holds every ``k``-th sample; with
        the default arguments it returns the metrics the run had over every step (its sidecar's); with others,
        the metrics over the samples it holds.
        """
        from .loop import metrics_of

        saved = self.info.metrics  # a run saved at a record rate: its metrics over every step it ran
        if saved is not None and band == DEFAULT_BAND and t_settle is None and hold == DEFAULT_HOLD:
            return _decoded_metrics(saved)
        t_settle = self.t[0] + 0.75 * self.duration if t_settle is None else t_settle
        k_settle = int(np.searchsorted(self.t, t_settle - 1e-9 * self.dt, side="left"))
        k_event = self._event_sample()  # the rejection time counts from a grasp or a disturbance's onset
        # the error as recorded (q_ref - q, what the loop streams as e), so the metrics read what plots show;
        # a task-space run's tip and RCM errors too
        task = bool(self.info.get("task_space"))
        return metrics_of(np.zeros_like(self.error), self.v, self.error, self.tau, self.tau_ff, self.effort_limit,
                          self.dt, band, k_settle, tip_error=self.tip_ref - self.tip if task else None,
                          rcm_error=self.rcm_error if task else None, k_event=k_event, hold=hold)

    def _event_sample(self) -> int:
        """The sample of ``info["event_time"]`` [s], the rejection time's origin (0 without an event).

        Raises:
            LapgraspError: the info's event time is not a finite number of seconds (an edited sidecar).
        """
        when = self.info.event_time
        if when is None:
            return 0
        if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when):
            raise LapgraspError(f"the run's event_time must be a finite time in s, got {when!r}")
        return int(np.searchsorted(self.t, when - 1e-9 * self.dt, side="left"))

    # -- tables ----------------------------------------------------------------

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of :meth:`to_pandas`, by name."""
        cols: dict[str, np.ndarray] = {"t": self.t}
        for j, name in enumerate(self.joint_names):
            cols[f"q_{name}"] = self.q[:, j]
            cols[f"q_ref_{name}"] = self.q_ref[:, j]
            cols[f"e_{name}"] = self.error[:, j]
            cols[f"v_{name}"] = self.v[:, j]
            cols[f"a_{name}"] = self.a[:, j]
            cols[f"tau_{name}"] = self.tau[:, j]
            cols[f"d_{name}"] = self.disturbance[:, j]
        for k, axis in enumerate("xyz"):
            cols[f"tip_{axis}"] = self.tip[:, k]
            cols[f"tip_ref_{axis}"] = self.tip_ref[:, k]
        if self.rcm_error is not None:
            cols["rcm_error"] = self.rcm_error
        return cols

    def to_pandas(self, every: int = 1) -> pd.DataFrame:
        """A DataFrame of the run, one row per sample (per ``every`` samples).

        Its columns are ``t`` and, per joint ``J``: ``q_J``, ``q_ref_J``,
        ``e_J`` (= q_ref - q), ``v_J``, ``a_J`` (the plant's acceleration), ``tau_J``, ``d_J``; then
        ``tip_x``..., ``tip_ref_x``... [m]; and ``rcm_error`` [m] for a run with a trocar.

        Args:
            every: Keep samples ``0, every, 2 every, ...`` (the record rate of :meth:`save`).
        """
        import pandas as pd

        return pd.DataFrame({name: column[::every] for name, column in self.columns().items()})

    def record_every(self, record_dt: float | None = None) -> int:
        """The samples per saved row: ``record_dt / dt``, or by default the fewest that keep a file small.

        The rows are samples ``0, every, 2 every, ...``: the last is the run's last only when the run's length
        is a whole number of rows.

        The default keeps rows x columns at most :data:`SAVED_VALUES` (about 2 MB of CSV): a 30 s run at 1 ms of
        a 2-joint robot is saved every 7 ms, an 11-joint trocar run every 10 ms. ``record_dt = dt`` saves every
        step (``--full-rate`` on the command line).

        Args:
            record_dt: The saved rows' spacing [s], a whole multiple of the run's ``dt``; ``None``: the default.

        Raises:
            LapgraspError: a ``record_dt`` that is not a positive whole multiple of ``dt``.
        """
        return record_every(self.t.size, len(self.joint_names), self.dt, record_dt, rcm=self.rcm_error is not None)

    def _saved_info(self, every: int) -> dict[str, Any]:
        """The sidecar of the run saved every ``every`` samples: what ran, the rows' ``dt``, the full-rate metrics."""
        if every == 1:
            return self.info | {"dt": self.dt}
        return self.info | {"dt": self.dt * every, "simulation_dt": self.info.simulation_dt or self.dt,
                            "metrics": _encoded_metrics(self.metrics())}

    def to_csv(self, path: str | Path, every: int = 1) -> Path:
        """Write the columns of :meth:`to_pandas` as CSV (atomically) and return the path.

        Each number is written in the shortest form that reads back to the same float (Python's
        ``repr``, as pandas writes them), not padded to 17 digits.

        Args:
            path: The CSV file to write.
            every: Keep every ``every``-th sample (:meth:`record_every`).
        """
        from ._io import atomic_write_text

        path = Path(path)
        atomic_write_text(path, self.to_pandas(every).to_csv(index=False, lineterminator="\n"))
        return path

    def to_parquet(self, path: str | Path, every: int = 1) -> Path:
        """Write the columns of :meth:`to_pandas` as Parquet (atomically), what ran inside the file.

        The sidecar's content (:meth:`save`'s JSON) is the file's ``lapgrasp`` metadata, as strict JSON.
        Needs pyarrow (``pip install 'lapgrasp[studies]'``).

        Args:
            path: The Parquet file to write.
            every: Keep every ``every``-th sample (:meth:`record_every`).
        """
        from ._io import atomic_write, require, strict_json

        require("pyarrow", "studies", "Parquet runs")
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(self.to_pandas(every), preserve_index=False)
        meta = dict(table.schema.metadata or {})
        meta[b"lapgrasp"] = strict_json(self._saved_info(every)).encode()
        table = table.replace_schema_metadata(meta)
        path = Path(path)
        atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
        return path

    def save(self, out_dir: str | Path, stem: str, format: str = "csv",  # noqa: A002 - the option
             shared: Mapping[str, tuple[float, float]] | None = None, note: str = "",
             record_dt: float | None = None) -> list[Path]:
        """Write the run into ``out_dir`` with its figure ``<stem>.png`` (:meth:`plot`).

        The file holds one row per ``record_dt`` (:meth:`record_every`: by default at most
        :data:`SAVED_VALUES` values, about 2 MB of CSV); its sidecar says so (``dt`` the rows' spacing,
        ``simulation_dt`` the step) and holds the metrics over every step, which :meth:`load`'s result
        returns. The figure is drawn from every step. The plant components' states (:attr:`plant_state`) are
        not written.

        Args:
            out_dir: The folder (created if missing).
            stem: The files' name without suffix.
            format: ``"csv"``: ``<stem>.csv`` and ``<stem>.json`` (what ran, for :meth:`load`; strict JSON, a
                number that is not finite is ``null``, :func:`lapgrasp._io.strict_json`). ``"parquet"``:
                one ``<stem>.parquet`` holding both (:meth:`to_parquet`).
            shared: The figure's shared axis limits (:func:`lapgrasp.plots.plot_result`).
            note: What the figure shares them with.
            record_dt: The rows' spacing [s], a whole multiple of ``dt`` (``dt``: every step); default: as above.

        The files are written all or nothing (:func:`lapgrasp._io.write_together`): each to a temporary
        beside it, moved onto the old ones only when all are complete, so a failure (a full disk, a file-size
        limit) leaves a previous run of the same name whole. Inside a caller's ``write_together`` block they
        join its set (``lapgrasp simulate`` adds the ``.md``).

        Returns:
            The files written.

        Raises:
            OutputError: a file could not be written (named); no file of the set was replaced.
        """
        from functools import partial

        from ._io import atomic_write, atomic_write_text, strict_json, write_together

        if format not in RUN_FORMATS:
            raise LapgraspError(f"format {format!r} is unknown; choose one of {', '.join(RUN_FORMATS)}")
        every = self.record_every(record_dt)  # refused before anything is written
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        png = out / f"{stem}.png"
        figure = plot_result(self, shared=shared, note=note)  # a plain Figure: no pyplot state
        with write_together():
            atomic_write(png, partial(figure.savefig, dpi=110))  # the temporary keeps .png, savefig's format
            if format == "parquet":
                return [self.to_parquet(out / f"{stem}.parquet", every), png]
            meta = out / f"{stem}.json"
            atomic_write_text(meta, strict_json(self._saved_info(every), indent=2) + "\n")  # inf as null
            return [self.to_csv(out / f"{stem}.csv", every), meta, png]

    @classmethod
    def load(cls, path: str | Path, robot: Robot | None = None) -> SimulationResult:
        """Read back a run :meth:`save` wrote: a ``.csv`` (with its ``.json``) or a ``.parquet``.

        Args:
            path: The run's ``.csv`` or ``.parquet`` file.
            robot: The robot it ran on, as :meth:`from_csv` takes it.
        """
        suffix = Path(path).suffix
        if suffix not in (".csv", ".parquet"):
            raise LapgraspError(f"{path}: a saved run is a .csv (with its .json beside it) or a .parquet, "
                                "written by `lapgrasp simulate --out`")
        return cls.from_csv(path, robot)

    @classmethod
    def from_csv(cls, path: str | Path, robot: Robot | None = None) -> SimulationResult:
        """Read back a result written by :meth:`save`: its CSV and the JSON beside it, or a Parquet file.

        It carries what the file holds (t, q, v, a, q_ref, e, tau, d, tip paths) and
        the robot it ran on; the integral state is not stored (and ``a`` is NaN from a CSV written
        by an earlier lapgrasp, which did not store it).

        Args:
            path: The run's ``.csv`` (its ``.json`` beside it) or ``.parquet`` file.
            robot: The robot it ran on, when its sidecar cannot load it (a robot built from an
                in-memory Pinocchio model, ``pinocchio-model:NAME``); by default the sidecar's.

        Raises:
            LapgraspError: a missing or malformed file, or columns that do not fit the robot.
        """
        from .model import load_robot

        path = Path(path)
        meta_path = path.with_suffix(".json") if path.suffix != ".parquet" else path
        info, df = _read_run(path, meta_path)
        _check_record_rate(info, meta_path)
        from .model import IN_MEMORY_PREFIX

        if robot is None and isinstance(info, dict) and str(info.get("robot", "")).startswith(IN_MEMORY_PREFIX):
            raise LapgraspError(f"{meta_path}: the run's robot was an in-memory Pinocchio model "
                                f"({info['robot']}), which no file describes: load it again and pass it, "
                                "SimulationResult.from_csv(path, robot=load_robot(model))")
        if robot is None:
            source, joints, args, q_locked, dt = _sidecar_robot(info, meta_path)
            robot = load_robot(source, joints=joints, args=args, q_locked=q_locked)
        else:
            dt = _sidecar_dt(info, meta_path)
        names = robot.joint_names
        missing = [c for j in names for c in (f"q_{j}", f"q_ref_{j}", f"tau_{j}", f"d_{j}") if c not in df]
        if missing:
            raise LapgraspError(f"{path}: columns {missing[:4]} are missing for the robot's joints {names}")

        missing = [c for c in ("t", *(f"v_{j}" for j in names), "tip_x", "tip_y", "tip_z", "tip_ref_x", "tip_ref_y",
                               "tip_ref_z") if c not in df]
        if missing:
            raise LapgraspError(f"{path}: columns {missing[:4]} are missing; it was not written by `lapgrasp simulate`")
        if len(df) < 2:
            raise LapgraspError(f"{path}: holds {len(df)} samples; a result needs at least two")
        try:
            values = df.to_numpy(dtype=float)
        except (TypeError, ValueError) as e:
            raise LapgraspError(f"{path}: holds values that are not numbers ({e})") from e
        if not np.isfinite(values).all():
            row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            raise LapgraspError(f"{path}: row {row + 2} holds a value that is not finite (NaN or inf)")
        if np.any(np.diff(df["t"].to_numpy(dtype=float)) <= 0):
            raise LapgraspError(f"{path}: its times t do not increase")

        def cols(prefix: str) -> FloatArray:
            return cast("FloatArray", df[[f"{prefix}{j}" for j in names]].to_numpy(dtype=float))

        q, q_ref = cols("q_"), cols("q_ref_")
        zeros = np.zeros_like(q)
        acc = cols("a_") if all(f"a_{j}" in df for j in names) else np.full_like(q, np.nan)
        result = cls(t=df["t"].to_numpy(dtype=float), q=q, v=cols("v_"), a=acc, tau=cols("tau_"), q_ref=q_ref,
                     v_ref=zeros, a_ref=zeros, error=q_ref - q, disturbance=cols("d_"), z=np.zeros((len(q), 0)),
                     saturated=np.zeros(q.shape, dtype=bool), joint_names=names, dt=dt,
                     info=RunInfo.of({k: v for k, v in info.items() if k != "dt"}),  # dt is the result's own
                     robot=robot,
                     rcm_error=df["rcm_error"].to_numpy(dtype=float) if "rcm_error" in df else None)
        result.__dict__["tip"] = df[["tip_x", "tip_y", "tip_z"]].to_numpy(dtype=float)  # cached_property's values
        result.__dict__["tip_ref"] = df[["tip_ref_x", "tip_ref_y", "tip_ref_z"]].to_numpy(dtype=float)
        return result

    # -- plots -------------------------------------------------------------------

    def plot(self, title: str | None = None, ax: Any = None) -> Figure:
        """A figure like the paper's: q and q_d per joint, the error, the torque.

        A task-space run's leads with its task: the tip error, the RCM error, the torques as fractions of their
        limits, then the posture errors (:func:`lapgrasp.plots.plot_task_result`, four panels).

        Args:
            title: The figure's title (default: the scenario's).
            ax: ``n + 2`` matplotlib axes to draw into (``plt.subplots(n + 2, 1, sharex=True)``; a task-space
                run: 4); default: a new pyplot figure, so ``plt.show()`` (or ``fig.show()``) shows it from a
                script.

        Returns:
            The figure drawn on.
        """
        return plot_result(self, title, axes=ax, pyplot=ax is None)


#: The values (rows x columns) a saved run holds at most by default (:meth:`SimulationResult.record_every`):
#: about 2 MB of CSV at the 19 characters a value takes.
SAVED_VALUES = 100_000


def saved_columns(n: int, *, rcm: bool) -> int:
    """The columns of a saved run of ``n`` joints (:meth:`SimulationResult.columns`): t, 7 per joint, the tips.

    Args:
        n: The joints.
        rcm: It has an RCM error column.
    """
    return 1 + 7 * n + 6 + int(rcm)


def record_every(samples: int, n: int, dt: float, record_dt: float | None = None, *, rcm: bool = False) -> int:
    """The samples per saved row of a run (:meth:`SimulationResult.record_every`).

    Args:
        samples: The run's samples.
        n: Its joints.
        dt: Its step [s].
        record_dt: The rows' spacing [s], a whole multiple of ``dt``; ``None``: at most :data:`SAVED_VALUES` values.
        rcm: It has an RCM error column.

    Raises:
        LapgraspError: a ``record_dt`` that is not a positive whole multiple of ``dt``.
    """
    if record_dt is None:
        return max(1, min(math.ceil(samples * saved_columns(n, rcm=rcm) / SAVED_VALUES), max(samples - 1, 1)))
    every = round(record_dt / dt) if math.isfinite(record_dt) and record_dt > 0 else 0
    if every < 1 or abs(every * dt - record_dt) > 1e-9 * record_dt:
        raise LapgraspError(f"record_dt = {record_dt!r} s must be a whole multiple of the run's dt = {dt:g} s "
                            "(record_dt = dt saves every step)")
    if every > max(samples - 1, 1):
        raise LapgraspError(f"record_dt = {record_dt!r} s leaves fewer than two rows of the run's "
                            f"{(samples - 1) * dt:g} s; give at most that")
    return int(every)
#: The non-finite metric values as a sidecar writes them (strict JSON has no inf or nan).
_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _encoded_metrics(metrics: Mapping[str, float]) -> dict[str, float | str]:
    """``metrics`` for a sidecar: a non-finite value as ``"inf"``, ``"-inf"`` or ``"nan"``."""
    return {k: (float(v) if math.isfinite(v) else repr(float(v))) for k, v in metrics.items()}


def _as_float(value: float) -> float:
    """``value`` as a float; an integer past a float's range as ``inf`` (an edited sidecar's ``10**400``)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _decoded_metrics(saved: Mapping[str, Any]) -> dict[str, float]:
    """A sidecar's metrics as numbers, read as data: a number, or one of :data:`_NON_FINITE`'s names.

    Raises:
        LapgraspError: a value that is neither (an edited sidecar).
    """
    out = {}
    for k, v in saved.items():
        if isinstance(v, str) and v in _NON_FINITE:
            out[str(k)] = _NON_FINITE[v]
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(_as_float(v)):
            out[str(k)] = float(v)
        else:
            raise LapgraspError(f"the run's saved metric {k!r} must be a number (or \"inf\", \"nan\"), got {v!r}")
    return out


def _check_record_rate(info: object, where: Path) -> None:
    """Refuse a sidecar whose record-rate entries are not what :meth:`SimulationResult.save` writes.

    Raises:
        LapgraspError: ``simulation_dt`` not a positive number, or ``metrics`` not a table of numbers.
    """
    if not isinstance(info, dict):
        return  # _sidecar_dt names what is wrong with it
    step = info.get("simulation_dt")
    if step is not None and (isinstance(step, bool) or not isinstance(step, (int, float))
                             or not (math.isfinite(_as_float(step)) and step > 0)):
        raise LapgraspError(f"{where}: simulation_dt must be a positive number of seconds, got {step!r}")
    saved = info.get("metrics")
    if saved is not None:
        if not isinstance(saved, dict):
            raise LapgraspError(f"{where}: metrics must be a table of the run's metrics, got {type(saved).__name__}")
        try:
            _decoded_metrics(saved)
        except LapgraspError as e:
            raise LapgraspError(f"{where}: {e}") from None


def _read_run(path: Path, meta_path: Path) -> tuple[Any, pd.DataFrame]:
    """A saved run's sidecar (as parsed JSON, unchecked) and its table; any failure as one LapgraspError line."""
    import json

    import pandas as pd

    from ._io import check_csv, read_json_text, read_parquet, require

    try:  # each file sized before it is parsed (lapgrasp.limits: max_cells, max_json_bytes)
        if path.suffix == ".parquet":
            require("pyarrow", "studies", "Parquet runs")
            table = read_parquet(path)
            raw = (table.schema.metadata or {}).get(b"lapgrasp")
            if raw is None:
                raise ValueError("it has no lapgrasp metadata (not written by `lapgrasp simulate`)")
            return json.loads(raw.decode("utf-8")), table.to_pandas()
        info = json.loads(read_json_text(meta_path))
        check_csv(path)
        return info, pd.read_csv(path)
    except LimitExceeded:  # a ValueError too: said as it is
        raise
    except FileNotFoundError as e:  # the file given first: a missing sidecar is named as the given file's
        missing = path if not path.is_file() else Path(e.filename or meta_path)
        what = "no such file" if missing == path else f"its sidecar {missing.name} is missing"
        raise LapgraspError(f"{path}: {what}; a saved result is a CSV with its .json beside it, "
                            "or a .parquet (written by `lapgrasp simulate --out`)") from e
    except (ValueError, OSError, RecursionError) as e:
        raise LapgraspError(f"{path}: not a lapgrasp result: {str(e).splitlines()[0] if str(e) else e!r}") from e
    except Exception as e:  # pyarrow's own errors on a file that is not Parquet
        if type(e).__module__.startswith("pyarrow"):
            raise LapgraspError(f"{path}: not a Parquet file: {str(e).splitlines()[0]}") from e
        raise


def _sidecar_robot(info: object, where: Path) -> tuple[str, list[str] | None, dict[str, Any] | None,
                                                   np.ndarray | None, float]:
    """The robot a result sidecar names, as data: ``(source, joints, args, q_locked, dt)``.

    A sidecar is data from whoever wrote it: its robot must be a shipped name,
    ``example-robot-data:NAME`` or a ``.urdf``/``.xacro`` path, its xacro
    arguments literals (numbers, booleans, plain names; checked again against
    the file's declarations by :func:`lapgrasp.description.check_xacro_args`).

    Raises:
        LapgraspError: naming the key and what it must be.
    """
    import re

    from .description import ERD_PREFIX, builtin_descriptions

    def bad(key: str, must: str) -> LapgraspError:
        return LapgraspError(f"{where}: {key} must be {must}; this sidecar was not written by lapgrasp, "
                             "or was edited")

    if not isinstance(info, dict):
        raise bad("the document", "a JSON object")
    source = info.get("robot")
    plain = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,255}")
    if not isinstance(source, str) or not (
            source in builtin_descriptions()
            or (source.startswith(ERD_PREFIX) and plain.fullmatch(source[len(ERD_PREFIX):]))
            or (source.endswith((".urdf", ".xacro")) and "\0" not in source and "$" not in source)):
        raise bad("robot", "a shipped robot name, example-robot-data:NAME or a .urdf/.xacro path")
    joints = info.get("joints")
    if joints is not None and (not isinstance(joints, list) or not all(isinstance(j, str) for j in joints)):
        raise bad("joints", "a list of joint names")
    args = info.get("robot_args") or None
    if args is not None and (not isinstance(args, dict) or not all(
            isinstance(k, str) and isinstance(v, (str, int, float, bool)) for k, v in args.items())):
        raise bad("robot_args", "an object of literal values")
    q_locked = info.get("q_locked")
    if q_locked is not None and q_locked != []:
        if not isinstance(q_locked, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                     and np.isfinite(x) for x in q_locked):
            raise bad("q_locked", "a list of finite numbers")
        q_locked = np.asarray(q_locked, dtype=float)
    else:
        q_locked = None
    return source, joints, args, q_locked, _sidecar_dt(info, where)


def _sidecar_dt(info: object, where: Path) -> float:
    """The sample spacing [s] a sidecar records, checked."""
    dt = info.get("dt") if isinstance(info, dict) else None
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (np.isfinite(dt) and dt > 0):
        raise LapgraspError(f"{where}: dt must be a positive number of seconds; this sidecar was not written by "
                            "lapgrasp, or was edited")
    return float(dt)


def rejection_header(band: float, hold: float = DEFAULT_HOLD) -> str:
    """The heading of a table's rejection-time column: its band and its hold, as every such table states them.

    Args:
        band: The band [rad].
        hold: The fraction of the run the error must end within the band for.
    """
    return f"rejection time [s] to {band:g} rad, held the last {100 * hold:g} % of the run"


def rejection_note(band: float, hold: float = DEFAULT_HOLD) -> str:
    """One sentence under a table that shows rejection times: what the number means.

    Args:
        band: The band [rad].
        hold: The fraction of the run the error must end within the band for.
    """
    return (f"Rejection time: from the start of the run, or from the event its cell names (a payload's grasp, "
            f"a step disturbance's onset), to when the error enters {band:g} rad for good: it stays within it "
            f"to the end, through at least the last {100 * hold:g} % of the run. \"not settled\" (inf) "
            f"otherwise; the max |e| after settling beside it says by how much.")


def rejection_text(value: float, info: Mapping[str, Any] | None = None, digits: int = 4) -> str:
    """A rejection time [s] as a table's cell shows it: ``not settled`` for ``inf``, the event it counts from.

    Args:
        value: The rejection time [s] (``inf``: not settled; ``nan``: the run diverged).
        info: The run's info: its ``event`` and ``event_time`` [s], if any, are named.
        digits: Significant digits.
    """
    if value == math.inf:
        return "not settled"
    if math.isnan(value):
        return "nan"
    event = (info or {}).get("event")
    when = (info or {}).get("event_time")
    return f"{value:.{digits}g}" + (f" after the {event} at {when:g} s" if event and when is not None else "")


def metrics_table(results: dict[str, SimulationResult], band: float = DEFAULT_BAND, hold: float = DEFAULT_HOLD,
                  *, note: bool = True) -> str:
    """A Markdown table of :meth:`SimulationResult.metrics` of several runs, and what its rejection time means.

    Args:
        results: The runs, by the name their row shows.
        band: The band [rad] of the rejection time.
        hold: The fraction of the run the error must end within the band for (:data:`DEFAULT_HOLD`).
        note: Add :func:`rejection_note` under the table.
    """
    head = ("| run | controller | RMS error [rad] | max error [rad] | max error after settling [rad] | "
            f"{rejection_header(band, hold)} | energy [N²m²s] | feedback energy [N²m²s] | "
            "peak torque [N m] | saturated |")
    rows = [head, "|" + "---|" * 10]
    for name, res in results.items():
        m = res.metrics(band=band, hold=hold)
        rows.append(
            f"| {name} | {res.info.get('controller', '')} | {m['rms_error']:.4g} | {m['max_error']:.4g} | "
            f"{m['error_after_settling']:.3g} | {rejection_text(m['rejection_time'], res.info)} | "
            f"{m['control_energy']:.5g} | {m['feedback_energy']:.4g} | {m['peak_torque']:.4g} | "
            f"{100 * m['saturated_fraction']:.1f} % |"
        )
    return "\n".join(rows) + (f"\n\n{rejection_note(band, hold)}" if note else "")


def task_table(name: str, result: SimulationResult, band: float = DEFAULT_BAND, hold: float = DEFAULT_HOLD,
               *, note: bool = True) -> str:
    """A task-space run's metrics as a Markdown table, one metric a row: its task first, its posture last.

    The rows: the tip error ``|x_d - x|`` (RMS, max, max after settling) and the RCM error (RMS, max) [mm];
    the peak torque over its limit (and at which joint) and the saturated fraction; the energies; then the
    joint errors against the posture reference, labelled as posture errors (the null space's task, not the
    tip's), with their rejection time.

    Args:
        name: The run's name (the value column's heading).
        result: The task-space run (``info["task_space"]``).
        band: The band [rad] of the posture's rejection time.
        hold: The fraction of the run the error must end within the band for (:data:`DEFAULT_HOLD`).
        note: Add the controller, what settling and the posture errors mean, and :func:`rejection_note`.
    """
    m = result.metrics(band=band, hold=hold)
    fraction = result.torque_fraction()
    if np.isfinite(fraction).any():
        j = int(np.nanargmax(fraction))
        limit = cast("FloatArray", result.torque_limit)
        peak = (f"{fraction[j]:.3g} ({result.joint_names[j]}: {np.max(np.abs(result.tau[:, j])):.4g} "
                f"of {limit[j]:.4g} N m)")
    else:
        peak = "no limits"
    saturated = (f"{100 * m['saturated_fraction']:.1f} % of samples" if result.effort_limit is not None
                 else "not saturating (no limits applied)")

    def mm(key: str) -> str:
        return "nan" if math.isnan(m[key]) else f"{1e3 * m[key]:.3g}"

    rows = [
        ("tip RMS error [mm]", mm("tip_rms_error")),
        ("tip max error [mm]", mm("tip_max_error")),
        ("tip max error after settling [mm]", mm("tip_error_after_settling")),
        ("RCM RMS error [mm]", mm("rcm_rms_error")),
        ("RCM max error [mm]", mm("rcm_max_error")),
        ("peak torque / limit", peak),
        ("saturated", saturated),
        ("peak torque [N m]", f"{m['peak_torque']:.4g}"),
        ("energy [N²m²s]", f"{m['control_energy']:.5g}"),
        ("feedback energy [N²m²s]", f"{m['feedback_energy']:.4g}"),
        ("posture RMS error [rad]", f"{m['rms_error']:.4g}"),
        ("posture max error [rad]", f"{m['max_error']:.4g}"),
        ("posture max error after settling [rad]", f"{m['error_after_settling']:.3g}"),
        (f"posture {rejection_header(band, hold)}", rejection_text(m["rejection_time"], result.info)),
    ]
    text = "\n".join([f"| metric | {name} |", "|---|---|", *(f"| {label} | {value} |" for label, value in rows)])
    if not note:
        return text
    return (f"{text}\n\nController: {result.info.get('controller', '')}.\n\n"
            "Tip error |x_d - x| against the task path, RCM error the distance from the trocar to the instrument "
            "axis; after settling: the last 25 % of the run. Posture errors are q_d - q against the posture "
            "reference the null space tracks: the task does not hold them to it.\n\n"
            f"{rejection_note(band, hold)}")


def run_table(name: str, result: SimulationResult, band: float = DEFAULT_BAND, hold: float = DEFAULT_HOLD) -> str:
    """One run's table as ``lapgrasp simulate`` prints and writes it.

    A task-space run's is :func:`task_table` (its tip and RCM errors first); another's :func:`metrics_table`.

    Args:
        name: The run's name.
        result: The run.
        band: The band [rad] of the rejection time.
        hold: The fraction of the run the error must end within the band for (:data:`DEFAULT_HOLD`).
    """
    if result.info.get("task_space"):
        return task_table(name, result, band, hold)
    return metrics_table({name: result}, band, hold)
