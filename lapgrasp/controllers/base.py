"""The shared half of every law: :class:`Gains` and :class:`Controller`, and the keys most laws take.

A law is one file of this package (``pd.py``, ``integral.py``, ...): its
:class:`Controller` subclass (its scenario name, its ``[controller]`` keys,
their validation, its state's size and start, its parameters per point, its
error loops) beside its arithmetic (``acceleration``, ``command``, ``rate``,
the interface :mod:`lapgrasp.controllers.pd` documents), which the one closed
loop (:mod:`lapgrasp.loop`) runs on either back-end. :mod:`lapgrasp.controllers.registry`
finds the files; nothing else names a law.

A controller is a function of time, state and its own internal state ``z``
(the integral, or the observer's ``w``): :meth:`Controller.evaluate` gives
``(u, z')`` (the loop's own ``control`` on Pinocchio), :meth:`Controller.step`
runs it as a sampled controller (the simulator holds ``u`` between samples),
:meth:`Controller.reset` restarts ``z`` (zero, or ``M(q0) v0`` for the observer).
A batch or a study runs the template's law at each point with some keys changed:
:meth:`Controller.at_point`, the same constructor a single run's controller went through.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pinocchio as pin

from ..analysis import ErrorLoop, continuous_stable
from ..exceptions import ControllerError, ScenarioError, UnstableGainsWarning
from ..loop import ANTI_WINDUP, LoopOptions, law_index, law_module, reference_control
from ..model import FRICTION_VELOCITY_SCALE, Robot
from ..schema import Key, Typed, read_keys, registry

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from .._typing import ArrayLike, BoolArray, FloatArray, IntArray
    from ..references import Reference

#: A gain as given: one number for every joint, or one per joint.
GainLike = float | Sequence[float] | np.ndarray


def gain_vector(name: str, value: GainLike, n: int) -> FloatArray:
    """``value`` as one gain per joint (a scalar applies to every joint), checked finite.

    Args:
        name: The gain's name, for the message.
        value: A scalar or ``n`` numbers.
        n: The number of joints.
    """
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or arr.size not in (1, n):
        raise ControllerError(f"{name} has {arr.size} entries; give one scalar or {n} (one per joint)")
    if not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} has non-finite entries: {arr}")
    return np.full(n, arr[0]) if arr.size == 1 else arr.copy()


@dataclass(frozen=True)
class Gains:
    """Diagonal gains per joint (the paper's eq. 10, one value per joint).

    Attributes:
        kp: ``K_P`` per joint [1/s^2].
        kd: ``K_D`` per joint [1/s].
        ki: ``K_I`` per joint [1/s^3] (zero for PD).
    """

    kp: FloatArray
    kd: FloatArray
    ki: FloatArray

    @classmethod
    def of(cls, n: int, kp: GainLike, kd: GainLike, ki: GainLike = 0.0) -> Gains:
        """Gains for ``n`` joints from scalars or per-joint sequences.

        Args:
            n: The number of joints.
            kp: ``K_P`` [1/s^2], a scalar or one per joint.
            kd: ``K_D`` [1/s], a scalar or one per joint.
            ki: ``K_I`` [1/s^3], a scalar or one per joint (zero for PD).
        """
        return cls(gain_vector("kp", kp, n), gain_vector("kd", kd, n), gain_vector("ki", ki, n))

    @classmethod
    def triple_pole(cls, n: int, pole: float) -> Gains:
        """Gains placing all three error poles at ``-pole`` [1/s].

        ``(s + p)^3 = s^3 + 3p s^2 + 3p^2 s + p^3``: the error decays as
        ``e^(-p t)`` (times a polynomial), with no oscillation.

        Args:
            n: The number of joints.
            pole: ``p`` [1/s] > 0.
        """
        if not pole > 0:
            raise ControllerError(f"pole must be > 0 1/s, got {pole}")
        return cls.of(n, kp=3 * pole**2, kd=3 * pole, ki=pole**3)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.kp.size

    def routh_hurwitz(self) -> BoolArray:
        """Per joint, whether ``s^3 + k_d s^2 + k_p s + k_i`` is Hurwitz.

        With ``k_i = 0`` (PD) the polynomial is ``s (s^2 + k_d s + k_p)``: the
        PD loop itself is stable iff ``k_d, k_p > 0``.
        """
        pd = (self.kp > 0) & (self.kd > 0)
        with_i = pd & (self.ki > 0) & (self.kd * self.kp > self.ki)
        return np.where(self.ki == 0, pd, with_i)

    def validate(self, *, integral: bool, allow_unstable: bool = False) -> None:
        """Raise (or warn, if allowed) unless the gains give a stable loop.

        Args:
            integral: The law has integral action: ``ki`` must be > 0 and pass Routh-Hurwitz (else zero).
            allow_unstable: Warn (:class:`~lapgrasp.exceptions.UnstableGainsWarning`) instead of raising
                when ``k_d k_p <= k_i``.

        Raises:
            ControllerError: non-positive gains, or ``k_d k_p <= k_i``.
        """
        for name, g in (("kp", self.kp), ("kd", self.kd)):
            if (g <= 0).any():  # the arrays' own any(): a batch validates every point, and np.any costs 4x
                raise ControllerError(f"{name} must be > 0 for every joint, got {g}")
        if not integral:
            if (self.ki != 0).any():
                raise ControllerError(f"ki = {self.ki} given to a controller without integral action; "
                                      "use ComputedTorqueIntegral or drop ki")
            return
        if (self.ki <= 0).any():
            raise ControllerError(f"ki must be > 0 for every joint with integral action, got {self.ki}")
        bad = self.kd * self.kp <= self.ki
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            msg = (f"gains break Routh-Hurwitz at joint {j}: kd*kp = {self.kd[j] * self.kp[j]:g} <= ki = "
                   f"{self.ki[j]:g}; the loop is unstable. Raise kd or kp, lower ki, or pass allow_unstable=True")
            if not allow_unstable:
                raise ControllerError(msg)
            warnings.warn(msg, UnstableGainsWarning, stacklevel=3)




#: ``[controller]`` keys of every law that choose the model it computes with; the scenario reads them and
#: builds that model (:meth:`lapgrasp.model.Robot.scaled`, :func:`lapgrasp.identification.identified_model`).
MODEL_KEYS = {
    "model_scale": Key("factor on the controller model's inertial parameters (model error; 1: the exact model)",
                       "", 1.0, "positive"),
    "model": Key("`identified:FILE`: compute with the parameters `lapgrasp identify` wrote (not with model_scale)",
                 "", None, "text"),
}
PD_KEYS = {"kp": Key("K_P per joint", "1/s^2"), "kd": Key("K_D per joint", "1/s")}
OPTION_KEYS = {
    "saturate": Key("clip the command at the robot's effort limits", default=False, kind="bool"),
    "feedforward": Key("subtract the measured disturbance (needs [disturbance] measurable = true)", default=False,
                       kind="bool"),
    "anti_windup": Key('with saturate: "conditional" or "back-calculation" (none if absent)', default=None,
                       kind="text"),
    "tracking_time": Key("T_t of back-calculation", "s", 0.05, "positive"),
}
INTEGRAL_KEYS = {
    "ki": Key("K_I per joint (Routh-Hurwitz: k_d k_p > k_i)", "1/s^3"),
    "allow_unstable": Key("accept Routh-Hurwitz-unstable gains, with a warning", default=False, kind="bool"),
}
#: The kinds of key a batch or a study may vary per point, and the rows one point's value has (``n``: joints).
POINT_KINDS = {"joints": "n", "xyz": 3, "number": 1, "positive": 1}


class Controller(Typed):
    """Base class of lapgrasp's controllers: a law with validated gains.

    A law a scenario names (``[controller] type``) declares its ``TOML_TYPE`` and ``KEYS``
    (:class:`lapgrasp.schema.Typed`); :meth:`from_table` builds it from the table, and
    :data:`lapgrasp.controllers.registry.CONTROLLERS` is the registry built from the law files.

    Args:
        robot: The model the controller computes with. It may differ from the
            plant's (model error): see :meth:`lapgrasp.model.Robot.with_model`.
        gains: :class:`Gains`, one value per joint, validated here.
        saturate: Clip the command at the robot's effort limits.
        feedforward: Subtract the measured disturbance from the command
            (needs a measurable disturbance).
        allow_unstable: Accept gains with ``k_d k_p <= k_i`` with a warning
            (integral controllers).
        anti_windup: With ``saturate``, keep the integral from winding up while a
            joint is at its limit: ``"conditional"`` stops integrating where the
            integral would push the joint further into saturation;
            ``"back-calculation"`` feeds ``(u - u_raw) / (T_t g)`` back into the
            integral (Astrom and Hagglund), ``g`` the torque per unit of the
            integral state (the law file's ``torque_per_state``).
        tracking_time: ``T_t`` [s] of back-calculation.

    Attributes:
        nz: Size of the internal state ``z``.
        ko: Observer gain per joint [1/s] (zero without an observer).
        z: The internal state of a sampled controller (see :meth:`step`).
        limit: Effort limits [N m] if ``saturate``, else ``None``.
    """

    SECTION = "controller"
    KEYS = PD_KEYS | OPTION_KEYS | MODEL_KEYS
    name: str = "controller"
    #: The law integrates the error: ``ki`` must pass Routh-Hurwitz (:meth:`Gains.validate`).
    integral: bool = False
    #: The law's file under ``lapgrasp/controllers/``, which the closed loop (:mod:`lapgrasp.loop`) runs: the
    #: module the class is defined in.
    law_file: ClassVar[str] = ""
    #: Keys of numeric kind (:data:`POINT_KINDS`) that every point of a batch shares all the same.
    SHARED_KEYS: ClassVar[tuple[str, ...]] = ()
    #: Keys of kind ``vector`` a point may vary, each with its entries' names (columns ``<key>_<entry>``).
    VECTORS: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: A key's argument of ``__init__`` when it is not the key's own name (``lambda``: ``lam``).
    ARGUMENTS: ClassVar[dict[str, str]] = {}
    #: The positional and keyword arguments the controller was made with (:attr:`_made` names them).
    _call: tuple[tuple[Any, ...], dict[str, Any]]
    #: The scenario tables the law reads beside ``[controller]`` (a task-space law's ``[task]``, ``[rcm]``), each
    #: with its keys; a scenario with a table another law reads, and this one does not, is refused.
    SECTIONS: ClassVar[dict[str, frozenset[str]]] = {}
    #: The keys of ``[initial]`` the law reads beside ``q`` and ``v`` (a task-space law's ``solve_ik``).
    INITIAL_KEYS: ClassVar[frozenset[str]] = frozenset()
    #: A scenario that runs the law: a shipped scenario's name and the ``[controller]`` keys changed in it, and
    #: the duration [s] it is cut to. The registry's meta-test (``tests/test_laws.py``) runs every law on its own.
    EXAMPLE: ClassVar[tuple[str, dict[str, Any], float] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.law_file = cls.__module__.rpartition(".")[2]

    def __new__(cls, *args: Any, **kwargs: Any) -> Controller:  # noqa: PYI034 - Self needs 3.11's typing
        """Keep the arguments the controller is made with (:meth:`at_point` remakes it with some changed)."""
        self = super().__new__(cls)
        self._call = (args, kwargs)  # bound to their names only when asked (_made): a batch makes N of these
        return self

    @functools.cached_property
    def _made(self) -> dict[str, Any]:
        """The arguments the controller was made with, by name (:meth:`at_point` remakes it with some changed)."""
        args, kwargs = self._call
        made = dict(_signature(type(self)).bind_partial(self, *args, **kwargs).arguments)
        del made["self"]
        return made

    @classmethod
    def refuse_foreign(cls, table: Mapping[str, Any]) -> dict[str, Any]:
        """Refuse the keys that other laws take, naming the laws that do (before any other check).

        A key at its default there (``allow_unstable = false``) says nothing: it is accepted, and left out.

        Args:
            table: The scenario's ``[controller]`` table.

        Returns:
            The table without the keys that said nothing.

        Raises:
            ScenarioError: a key of another law (``ki`` for PD, ``observer_gain`` without an observer).
        """
        laws = registry(Controller)
        out = {}
        for key, value in table.items():
            if key == "type" or key in cls.KEYS:
                out[key] = value
                continue
            takers = [name for name, law in laws.items() if key in law.KEYS]
            if not takers:
                out[key] = value  # unknown to every law: the key check names it
            elif not all(_same(value, laws[t].KEYS[key].default) for t in takers):
                raise ScenarioError(f"[controller] {key} is given, but type {table.get('type', cls.TOML_TYPE)!r} "
                                    f"does not take it ({', '.join(takers)} do); drop {key} or change the type")
        return out

    @classmethod
    def from_table(cls, table: Mapping[str, Any], model: Robot, *,
                   reference: Reference | None = None) -> Controller:
        """The law a scenario's ``[controller]`` describes, computing with ``model``.

        Every key is read by its kind (:func:`lapgrasp.schema.read_keys`); :data:`MODEL_KEYS` chose
        ``model`` already.

        Args:
            table: The ``[controller]`` table.
            model: The model the law computes with (the plant's, scaled or identified).
            reference: The joint reference (the adaptive law's ``gamma_rate`` whitens along it).

        Raises:
            ScenarioError: a missing, unknown or ill-typed key.
            ControllerError: gains the law refuses (sizes, Routh-Hurwitz).
        """
        table = cls.refuse_foreign(table)
        args = read_keys(cls.SECTION, cls.KEYS, table, model.nv)
        for key in MODEL_KEYS:
            args.pop(key)
        gains = Gains(args.pop("kp"), args.pop("kd"), args.pop("ki", np.zeros(model.nv)))
        return cls(model, gains, **{cls.ARGUMENTS.get(k, k): v for k, v in args.items()})

    @classmethod
    def from_scenario(cls, spec: Mapping[str, Any], robot: Robot, model: Robot, reference: Reference | None,
                      duration: float, dt: float) -> tuple[Controller, Reference, FloatArray | None, dict[str, Any]]:
        """The law a scenario describes: ``(controller, joint reference, q0 or None, run info)``.

        Here: :meth:`from_table` on ``[controller]``, tracking ``[reference]``. A law that reads more of the
        scenario (its :data:`SECTIONS`) says how in its own file.

        Args:
            spec: The whole scenario, checked key by key.
            robot: The plant.
            model: The model the law computes with (the plant's, scaled or identified).
            reference: ``[reference]``, read (``None``: the scenario has none).
            duration: The run's length [s].
            dt: The plant step [s].

        Raises:
            ScenarioError: a table or an ``[initial]`` key of another law, or no ``[reference]``.
        """
        laws = registry(Controller)
        ctype = spec["controller"]["type"]
        for section in spec:
            readers = [name for name, law in laws.items() if section in law.SECTIONS]
            if readers and section not in cls.SECTIONS:
                raise ScenarioError(f"[{section}] is for {', '.join(readers)}; [controller] type is {ctype!r}")
        for key in spec.get("initial", {}):
            readers = [name for name, law in laws.items() if key in law.INITIAL_KEYS]
            if readers and key not in cls.INITIAL_KEYS:
                raise ScenarioError(f"[initial] {key} is for {', '.join(readers)}; [controller] type is {ctype!r}")
        if reference is None:
            raise ScenarioError(f"a scenario needs [reference] for [controller] type {ctype!r}")
        return cls.from_table(spec["controller"], model, reference=reference), reference, None, {}

    @classmethod
    def point_keys(cls) -> dict[str, Key]:
        """The keys a batch or a study may vary per point: every numeric one (:data:`POINT_KINDS`) but the shared.

        And the vectors the law names in :data:`VECTORS`.
        """
        return {k: key for k, key in cls.KEYS.items()
                if (key.kind in POINT_KINDS or k in cls.VECTORS) and k not in cls.SHARED_KEYS}

    def entries(self, key: str) -> tuple[str, ...]:
        """The names of the entries of one point's value of ``key`` (empty: a single number).

        A per-joint key's are the joints', an ``xyz`` key's the axes', a vector's its :data:`VECTORS`.

        Args:
            key: One of :meth:`point_keys`.
        """
        kind = self.KEYS[key].kind
        if key in self.VECTORS:
            return self.VECTORS[key]
        if kind == "joints":
            return tuple(self.robot.joint_names)
        return ("x", "y", "z") if kind == "xyz" else ()

    def point_values(self) -> dict[str, FloatArray]:
        """This controller's value of each key of :meth:`point_keys` but ``model_scale`` (the model's, not the law's).

        One number per entry (:meth:`entries`), or one number; a key without a value (an optional one left out)
        is left out.
        """
        defaults = {p.name: p.default for p in _signature(type(self)).parameters.values()
                    if p.default is not inspect.Parameter.empty}
        args = defaults | self._made
        out = {}
        for key in self.point_keys():
            name = self.ARGUMENTS.get(key, key)
            value = getattr(self.gains, key) if key in ("kp", "kd", "ki") and "gains" in args else args.get(name)
            if key == "model_scale" or value is None:
                continue
            out[key] = np.broadcast_to(np.asarray(value, float), (max(len(self.entries(key)), 1),)).copy()
        return out

    def at_point(self, robot: Robot, values: Mapping[str, Any]) -> Controller:
        """This controller at one point of a batch: its law on ``robot``, with the keys ``values`` changed.

        The point's controller is made by the constructor this one was, with the same arguments but these,
        so it validates them as a single run's would, and a batch's point is its own :func:`lapgrasp.simulate`.
        Gains that leave a loop unstable are what a batch explores: the point is made all the same
        (``allow_unstable``, where the law takes it), and :meth:`stable` says so.

        Args:
            robot: The model the point's controller computes with (the plant's, scaled by its model error;
                with ``model_scale`` among ``values``, scaled by it here).
            values: Keys of :meth:`point_keys` (``kp``, ``observer_gain``, ...) and the point's value of each.

        Raises:
            ControllerError: a key this law does not vary, or a value it refuses.
        """
        args = dict(self._made)
        args[next(iter(args))] = robot  # every law's first argument is its model
        keys = self.point_keys()
        for key, value in values.items():
            if key not in keys:
                raise ControllerError(f"{key!r} is not a key {type(self).__name__} varies per point; it varies: "
                                      f"{', '.join(keys) or 'none'}")
            name = self.ARGUMENTS.get(key, key)
            if key == "model_scale":  # the model's: the point computes with robot scaled by it
                args[next(iter(args))] = robot.scaled(float(value))
            elif key in ("kp", "kd", "ki") and "gains" in args:
                args["gains"] = replace(args["gains"], **{key: gain_vector(key, value, robot.nv)})
            elif name in args or name in _signature(type(self)).parameters:
                args[name] = value
            else:
                raise ControllerError(f"{type(self).__name__} takes {key!r} in a scenario but not per point")
        if "allow_unstable" in _signature(type(self)).parameters:
            args["allow_unstable"] = True
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnstableGainsWarning)
            return type(self)(**args)

    def stable(self) -> bool:
        """Whether every error loop the law closes on the nominal model decays (:meth:`error_loops`)."""
        return all(continuous_stable(loop) for loop in self.error_loops())

    def __init__(self, robot: Robot, gains: Gains, *, saturate: bool = False, feedforward: bool = False,
                 allow_unstable: bool = False, anti_windup: str | None = None, tracking_time: float = 0.05) -> None:
        if gains.n != robot.nv:
            raise ControllerError(f"gains are for {gains.n} joints; the robot has {robot.nv} ({robot.joint_names})")
        self._validate_gains(gains, allow_unstable=allow_unstable)
        self.gains = gains
        self.ko = np.zeros(robot.nv)
        self.nz = self._state_size(robot)
        self.robot = robot
        self.model = robot.model
        self.n = robot.nv
        self.saturate = bool(saturate)
        self.feedforward = bool(feedforward)
        self.limit = robot.effort_limit if saturate else None
        if self.limit is not None and not np.all(np.isfinite(self.limit) & (self.limit > 0)):
            raise ControllerError(f"saturate=True needs positive, finite effort limits; the robot has {self.limit}")
        self.z = np.zeros(self.nz)
        LoopOptions(saturate=self.saturate, anti_windup=anti_windup).validate(self.law_file)
        if not (np.isfinite(tracking_time) and tracking_time > 0):
            raise ControllerError(f"tracking_time must be > 0 s, got {tracking_time}")
        self.anti_windup = anti_windup
        self.tracking_time = float(tracking_time)
        #: Back-calculation gain per joint, 1 / (T_t g) [integral-state rate per N m].
        self.kb = np.zeros(robot.nv)
        if anti_windup == "back-calculation":
            torque = law_module(self.law_file).torque_per_state(gains.ki, np.diag(robot.mass_matrix(robot.neutral())))
            # a joint without an integral (k_i = 0) has nothing to wind up: no feedback there (1/0 was inf, and NaN)
            self.kb = np.divide(1.0, self.tracking_time * torque, out=np.zeros(robot.nv), where=torque > 0)
        self._control: Callable[..., None] | None = None  # the loop's control on Pinocchio, at the first evaluate

    def __getstate__(self) -> dict[str, Any]:
        """What pickles: all but the caches (Pinocchio's data, the loop's control on Pinocchio), made anew on use."""
        state = dict(self.__dict__)
        state.pop("data", None)
        state["_control"] = None
        return state

    @functools.cached_property
    def data(self) -> pin.Data:
        """The controller's own Pinocchio data (never shared with the plant), made when first used."""
        return self.model.createData()

    #: A regressor law's base columns among the model's parameters, and its own parameters (none here).
    basis: IntArray = np.zeros(0, dtype=np.int64)
    law_parameters: FloatArray = np.zeros(0)

    def _validate_gains(self, gains: Gains, *, allow_unstable: bool) -> None:
        gains.validate(integral=self.integral, allow_unstable=allow_unstable)

    def _state_size(self, robot: Robot) -> int:
        return robot.nv if self.integral else 0

    def error_loops(self) -> list[ErrorLoop]:
        """The linear error loops the law closes on the nominal model (:class:`lapgrasp.analysis.ErrorLoop`).

        :func:`lapgrasp.simulation.check_step` holds a step to them, and :meth:`stable` reads them. Here:
        ``e'' + kd e' + kp e + ki int(e) = 0`` per joint.
        """
        return [ErrorLoop.pid(f"joint {name!r}", float(kp), float(kd), float(ki)) for name, kp, kd, ki in
                zip(self.robot.joint_names, self.gains.kp, self.gains.kd, self.gains.ki, strict=True)]

    def reset(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> None:
        """Restart the internal state: :meth:`initial_state` at ``(q0, v0)``.

        Args:
            q0: The initial position [rad], or ``None``.
            v0: The initial velocity [rad/s], or ``None``.
        """
        self.z = self.initial_state(q0, v0)

    def initial_state(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> FloatArray:
        """The internal state at the start of a run from ``(q0, v0)``.

        Zero here (an integral starts empty).

        Args:
            q0: The initial position [rad], or ``None``.
            v0: The initial velocity [rad/s], or ``None``.
        """
        return np.zeros(self.nz)

    #: A task-space law's frames (ids on the controller's model), in the order its ``K`` holds them.
    task_frames: tuple[int, ...] = ()

    def task_reference(self, t: ArrayLike) -> FloatArray | None:
        """A task-space law's task reference ``(x_d, v_d, a_d)`` at times ``t``, ``(T, 9)``; ``None`` here.

        Args:
            t: The times [s].
        """
        return None

    def evaluate(self, q: FloatArray, v: FloatArray, z: FloatArray, q_d: FloatArray, v_d: FloatArray,
                 a_d: FloatArray, d_meas: FloatArray | None,
                 x_ref: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """The command and the rate of the internal state.

        Args:
            q: Measured position [rad].
            v: Measured velocity [rad/s].
            z: Internal state.
            q_d: Reference position [rad].
            v_d: Reference velocity [rad/s].
            a_d: Reference acceleration [rad/s^2].
            d_meas: Measured disturbance [N m] when fed forward, else ``None``.
            x_ref: A task-space law's task reference ``(x_d, v_d, a_d)`` (9 numbers [m, m/s, m/s^2]).

        Returns:
            ``(u, z')``: torque [N m] (saturated if asked) and ``dz/dt``.
        """
        if self._control is None:
            self._control = reference_control(self.model, self.task_frames)
        n = self.n
        g = self.gains
        u = np.zeros(n)
        zdot = np.zeros(self.nz)
        lim = self.limit if self.limit is not None else np.full(n, np.inf)
        law = law_module(self.law_file)
        K = np.zeros((max(len(self.task_frames), 1), 6, n + 5))
        tw = np.zeros((law.ROWS if law.USES_TASK else 1, max(n, 9)))
        if law.USES_TASK:
            if x_ref is None or np.shape(x_ref) != (9,):
                raise ControllerError("a task-space law needs x_ref, the task reference (x_d, v_d, a_d): 9 numbers")
            tw[0, :9] = x_ref
        self._control(law_index(self.law_file), np.zeros(0), self.basis, self.law_parameters, np.asarray(q, float),
                      np.asarray(v, float), np.asarray(z, float), np.asarray(q_d, float), np.asarray(v_d, float),
                      np.asarray(a_d, float), np.zeros(n) if d_meas is None else np.asarray(d_meas, float), g.kp,
                      g.kd, g.ki, self.ko, self.kb, lim, self.limit is not None, ANTI_WINDUP[self.anti_windup],
                      d_meas is not None, 1.0 / FRICTION_VELOCITY_SCALE, np.zeros((7, n)), np.zeros((6, n)),
                      np.zeros((n, n)), np.zeros((n, self.basis.size)), np.zeros(0), K, tw, u, zdot)
        return u, zdot

    def step(self, q: FloatArray, v: FloatArray, q_d: FloatArray, v_d: FloatArray, a_d: FloatArray,
             dt: float, d_meas: FloatArray | None = None) -> FloatArray:
        """Run one sample of a sampled controller and advance its state by ``dt`` [s].

        The integral is advanced by forward Euler, as a digital controller does.

        Args:
            q: Measured position [rad].
            v: Measured velocity [rad/s].
            q_d: Reference position [rad].
            v_d: Reference velocity [rad/s].
            a_d: Reference acceleration [rad/s^2].
            dt: The sample period [s].
            d_meas: Measured disturbance [N m] when fed forward, else ``None``.

        Returns:
            The torque [N m] to hold until the next sample.
        """
        u, zdot = self.evaluate(q, v, self.z, q_d, v_d, a_d, d_meas)
        if self.nz:
            self.z = self.z + dt * zdot
        return u

    def describe(self) -> str:
        """One line naming the controller and its gains."""
        g = self.gains
        parts = [f"kp={format_gains(g.kp)}", f"kd={format_gains(g.kd)}"]
        if self.integral:
            parts.append(f"ki={format_gains(g.ki)}")
        return f"{self.name} ({', '.join(parts)})"


def _same(value: Any, default: Any) -> bool:
    """Whether a scenario's ``value`` is the key's ``default`` (a number by value, ``True`` is not ``1``)."""
    if isinstance(value, bool) or isinstance(default, bool) or value is None or default is None:
        return value is default
    try:
        return bool(value == default)
    except (TypeError, ValueError):  # an array against a scalar, say
        return False


_SIGNATURES: dict[type, inspect.Signature] = {}


def _signature(cls: type) -> inspect.Signature:
    """``cls.__init__``'s signature (read once a class)."""
    if cls not in _SIGNATURES:
        _SIGNATURES[cls] = inspect.signature(cls.__init__)  # type: ignore[misc]  # the class's own, read once
    return _SIGNATURES[cls]


def format_gains(x: FloatArray) -> str:
    """Gains for a line: one number if every joint has it, else the list.

    Args:
        x: One gain per joint.
    """
    return f"{x[0]:g}" if np.all(x == x[0]) else "[" + ", ".join(f"{v:g}" for v in x) + "]"

