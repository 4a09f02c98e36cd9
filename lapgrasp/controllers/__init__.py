"""Computed-torque (inverse-dynamics) controllers, with and without integral action.

All three cancel the model's dynamics, ``u = M(q) a_ref + C(q, v) v + g(q)``,
computed in one RNEA call as ``rnea(q, v, a_ref)``, with the tracking error
``e = q_d - q``:

- :class:`ComputedTorque`: the paper's eq. (13), ``a_ref = a_d + K_D e' + K_P e``.
- :class:`ComputedTorqueIntegral`: the paper's eq. (7)-(8), integral action in
  acceleration space, ``a_ref = a_d + K_D e' + K_P e + K_I int(e)``. Under a
  constant torque ``d`` its integral must settle at ``M(q)^-1 d``, which is
  constant only where ``M`` is: along a moving ``q_d`` on a plant whose
  ``M(q)`` varies, a small periodic error remains.
- :class:`ComputedTorqueTorqueIntegral`: integral action in torque space,
  ``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``.
  Near a configuration it has the same error polynomial; its integral
  settles at ``-d`` whatever ``M(q)`` does, so no residual is left.

- :class:`ComputedTorqueObserver`: computed torque with PD that cancels the
  estimate ``r`` of a generalized-momentum disturbance observer (De Luca and
  Mattone 2003), ``u = rnea(q, v, a_d + K_D e' + K_P e) - r``. With
  ``p = M(q) v`` and the observer state ``w``, ``r = K_O (p - w)``,
  ``w' = u + C(q, v)^T v - g(q) + r``, ``w(0) = p(0)``: on an exact model
  ``r' = K_O (d - r)``, a first-order estimate of the disturbance torque that
  needs neither the acceleration nor ``M^-1``. A constant ``d`` is rejected
  exactly whatever ``M(q)`` does along the path, and whatever the model gets
  wrong (a torque the model mispredicts is part of what ``r`` estimates) is
  cancelled within the observer's bandwidth.

With ``e`` the error of every joint, the closed loop of the last two is, per
joint, ``e'' + k_d e' + k_p e + k_i int(e) = -delta`` with
``delta = M^-1 d`` (the paper's eq. 9, written consistently), stable iff
``k_d, k_p, k_i > 0`` and ``k_d k_p > k_i`` (Routh-Hurwitz).

Each law's arithmetic is one file of this package (``pd.py``, ``integral.py``,
``torque_integral.py``, ``observer.py``), which the one closed loop
(:mod:`lapgrasp.loop`) runs on either back-end; a class here validates the
gains and options and names its file (``law_file``).

A controller is a function of time, state and its own internal state ``z``
(the integral, or the observer's ``w``): :meth:`Controller.evaluate` gives
``(u, z')`` (the loop's own ``control`` on Pinocchio), :meth:`Controller.step`
runs it as a sampled controller (the simulator holds ``u`` between samples),
:meth:`Controller.reset` restarts ``z`` (zero, or ``M(q0) v0`` for the observer).
"""

from __future__ import annotations

import importlib
import pkgutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from scipy.linalg.blas import dsymv

from .._io import show
from ..exceptions import AdaptationRateWarning, ControllerError, ScenarioError, UnstableGainsWarning
from ..loop import ANTI_WINDUP, LoopOptions, law_index, law_module, reference_control, register_laws
from ..model import FRICTION_VELOCITY_SCALE, Robot
from ..parameters import BaseParameters, physical_parameters, stacked_regressor
from ..schema import Key, Typed, read_keys, registry

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping
    from typing import Any

    from .._typing import ArrayLike, BoolArray, FloatArray, IntArray
    from ..references import Reference

# the law files beside this one are the loop's to run: handed over here, so the loop imports no law file itself
register_laws(importlib.import_module(f"{__name__}.{info.name}") for info in pkgutil.iter_modules(__path__))

GainLike = float | Sequence[float] | np.ndarray


def _gain(name: str, value: GainLike, n: int) -> FloatArray:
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
        return cls(_gain("kp", kp, n), _gain("kd", kd, n), _gain("ki", ki, n))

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
            if np.any(g <= 0):
                raise ControllerError(f"{name} must be > 0 for every joint, got {g}")
        if not integral:
            if np.any(self.ki != 0):
                raise ControllerError(f"ki = {self.ki} given to a controller without integral action; "
                                      "use ComputedTorqueIntegral or drop ki")
            return
        if np.any(self.ki <= 0):
            raise ControllerError(f"ki must be > 0 for every joint with integral action, got {self.ki}")
        bad = self.kd * self.kp <= self.ki
        if np.any(bad):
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
_PD_KEYS = {"kp": Key("K_P per joint", "1/s^2"), "kd": Key("K_D per joint", "1/s")}
_OPTION_KEYS = {
    "saturate": Key("clip the command at the robot's effort limits", default=False, kind="bool"),
    "feedforward": Key("subtract the measured disturbance (needs [disturbance] measurable = true)", default=False,
                       kind="bool"),
    "anti_windup": Key('with saturate: "conditional" or "back-calculation" (none if absent)', default=None,
                       kind="text"),
    "tracking_time": Key("T_t of back-calculation", "s", 0.05, "positive"),
    "allow_unstable": Key("accept Routh-Hurwitz-unstable gains, with a warning (integral laws)", default=False,
                          kind="bool"),
}
_INTEGRAL_KEYS = {"ki": Key("K_I per joint (Routh-Hurwitz: k_d k_p > k_i)", "1/s^3")}
#: What a key means to a law that does not take it: the hint its refusal gives.
_ELSEWHERE = {
    "ki": "[controller] ki is given, but type {type!r} has no integral action; use 'computed-torque-integral' or "
          "drop ki",
    "observer_gain": "[controller] observer_gain is given, but type {type!r} has no observer; use "
                     "'computed-torque-observer' or drop observer_gain",
    "allow_unstable": "[controller] allow_unstable applies to integral controllers only",
}


class Controller(Typed):
    """Base class of lapgrasp's controllers: a :class:`Law` with validated gains.

    A law a scenario names (``[controller] type``) declares its ``TOML_TYPE`` and ``KEYS``
    (:class:`lapgrasp.schema.Typed`); :meth:`from_table` builds it from the table, and :data:`CONTROLLERS`
    is the registry built from the classes.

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
            integral state (``k_i M_jj(q_0)`` for the acceleration-level integral,
            1 for the torque-level one).
        tracking_time: ``T_t`` [s] of back-calculation.
        observer_gain: ``K_O`` [1/s] of a momentum law, scalar or one per joint.

    Attributes:
        nz: Size of the internal state ``z``.
        ko: Observer gain per joint [1/s] (zero without an observer).
        z: The internal state of a sampled controller (see :meth:`step`).
        limit: Effort limits [N m] if ``saturate``, else ``None``.
    """

    SECTION = "controller"
    KEYS = _PD_KEYS | _OPTION_KEYS | MODEL_KEYS
    name: str = "controller"
    integral: bool = False
    #: Whether the law reads a momentum observer's terms (and takes ``observer_gain``).
    momentum: bool = False
    #: The law's file under ``lapgrasp/controllers/``, which the closed loop (:mod:`lapgrasp.loop`) runs.
    law_file: str

    @classmethod
    def refuse_foreign(cls, table: Mapping[str, Any]) -> None:
        """Refuse the keys that other laws take, naming the law that does (before any other check).

        Args:
            table: The scenario's ``[controller]`` table.

        Raises:
            ScenarioError: a key of another law (``ki`` for PD, ``observer_gain`` without an observer).
        """
        for key, message in _ELSEWHERE.items():
            if key in table and key not in cls.KEYS:
                raise ScenarioError(message.format(type=table.get("type", cls.TOML_TYPE)))
        if table.get("allow_unstable") is True and not cls.integral:  # false says nothing: it is accepted
            raise ScenarioError(_ELSEWHERE["allow_unstable"])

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
        cls.refuse_foreign(table)
        args = read_keys(cls.SECTION, cls.KEYS, table, model.nv)
        for key in MODEL_KEYS:
            args.pop(key)
        gains = Gains(args.pop("kp"), args.pop("kd"), args.pop("ki", np.zeros(model.nv)))
        return cls(model, gains, **args)

    def __init__(self, robot: Robot, gains: Gains, *, saturate: bool = False, feedforward: bool = False,
                 allow_unstable: bool = False, anti_windup: str | None = None, tracking_time: float = 0.05,
                 observer_gain: GainLike | None = None) -> None:
        if gains.n != robot.nv:
            raise ControllerError(f"gains are for {gains.n} joints; the robot has {robot.nv} ({robot.joint_names})")
        self._validate_gains(gains, allow_unstable=allow_unstable)
        momentum = self.momentum
        if momentum:
            if observer_gain is None:
                raise ControllerError(f"{type(self).__name__} needs observer_gain, K_O [1/s]")
            robot._refuse_mimic("the momentum observer (it needs computeCoriolisMatrix)")
            self.ko = _gain("observer_gain", observer_gain, robot.nv)
            if np.any(self.ko <= 0):
                raise ControllerError(f"observer_gain must be > 0 1/s for every joint, got {self.ko}")
        elif observer_gain is not None:
            raise ControllerError(f"observer_gain given to {type(self).__name__}, which has no observer; "
                                  "use ComputedTorqueObserver or drop it")
        else:
            self.ko = np.zeros(robot.nv)
        self.gains = gains
        self.nz = self._state_size(robot)
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()  # its own: never shared with the plant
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
            law = importlib.import_module(f"{__name__}.{self.law_file}")
            torque = law.torque_per_state(gains.ki, np.diag(robot.mass_matrix(robot.neutral())))
            self.kb = 1.0 / (self.tracking_time * torque)
        self._control: Callable[..., None] | None = None  # the loop's control on Pinocchio, at the first evaluate

    #: A regressor law's base columns among the model's parameters, and its own parameters (none here).
    basis: IntArray = np.zeros(0, dtype=np.int64)
    law_parameters: FloatArray = np.zeros(0)

    def _validate_gains(self, gains: Gains, *, allow_unstable: bool) -> None:
        gains.validate(integral=self.integral, allow_unstable=allow_unstable)

    def _state_size(self, robot: Robot) -> int:
        return robot.nv if (self.integral or self.momentum) else 0

    def error_loops(self) -> list[tuple[str, tuple[float, float, float]]]:
        """The linear error loops the law closes on the nominal model, each as ``(label, (kp, kd, ki))``.

        A loop is ``e'' + kd e' + kp e + ki int(e) = 0``; a first-order one of rate
        ``r`` (an observer's) is ``(0, r, 0)``. :func:`lapgrasp.simulation.check_step`
        holds a step to them. Here: one per joint, and the observer's per joint.
        """
        loops = [(f"joint {name!r}", (float(kp), float(kd), float(ki))) for name, kp, kd, ki in
                 zip(self.robot.joint_names, self.gains.kp, self.gains.kd, self.gains.ki, strict=True)]
        if self.momentum:
            loops += [(f"the observer of joint {name!r}", (0.0, float(ko), 0.0))
                      for name, ko in zip(self.robot.joint_names, self.ko, strict=True)]
        return loops

    def reset(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> None:
        """Restart the internal state: :meth:`initial_state` at ``(q0, v0)``.

        Args:
            q0: The initial position [rad], or ``None``.
            v0: The initial velocity [rad/s], or ``None``.
        """
        self.z = self.initial_state(q0, v0)

    def initial_state(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> FloatArray:
        """The internal state at the start of a run from ``(q0, v0)``.

        Zero for an integral; ``M(q0) v0`` for the momentum observer, so that its
        estimate starts at zero (zero too when ``v0`` is not given).

        Args:
            q0: The initial position [rad], or ``None``.
            v0: The initial velocity [rad/s], or ``None``.
        """
        if not self.momentum or v0 is None or q0 is None:
            return np.zeros(self.nz)
        p: FloatArray = dsymv(1.0, pin.crba(self.model, self.data, np.asarray(q0, float)), np.asarray(v0, float))
        return p

    #: A task-space law's frames (ids on the controller's model), in the order its ``K`` holds them.
    task_frames: tuple[int, ...] = ()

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
        parts = [f"kp={_fmt(g.kp)}", f"kd={_fmt(g.kd)}"]
        if self.integral:
            parts.append(f"ki={_fmt(g.ki)}")
        if self.momentum:
            parts.append(f"ko={_fmt(self.ko)}")
        return f"{self.name} ({', '.join(parts)})"


def _gain_matrix(value: GainLike, n: int) -> FloatArray:
    """An adaptation gain, as a matrix.

    From a scalar or ``n`` numbers (a diagonal), or an ``n x n`` symmetric positive-definite matrix.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:
        if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
            raise ControllerError(f"gamma as a matrix must be {n} x {n} finite numbers (one row per base parameter)")
        if not np.allclose(arr, arr.T, rtol=1e-12, atol=0):
            raise ControllerError("gamma as a matrix must be symmetric")
        if np.linalg.eigvalsh(arr)[0] <= 0:
            raise ControllerError(f"gamma must be positive definite; its eigenvalues are {np.linalg.eigvalsh(arr)}")
        return arr.copy()
    diag = _gain("gamma", value, n)
    if np.any(diag <= 0):
        raise ControllerError(f"gamma must be > 0 for every base parameter, got {diag}")
    return np.diag(diag)


def _fmt(x: FloatArray) -> str:
    return f"{x[0]:g}" if np.all(x == x[0]) else "[" + ", ".join(f"{v:g}" for v in x) + "]"


class ComputedTorque(Controller):
    """Computed torque with PD, the paper's eq. (13).

    ``u = M(q) (a_d + K_D (v_d - v) + K_P (q_d - q)) + C(q, v) v + g(q)``.

    Args: as :class:`Controller`; ``gains.ki`` must be zero.
    """

    TOML_TYPE = "computed-torque"
    name = "computed torque, PD (eq. 13)"
    integral = False
    law_file = "pd"  # lapgrasp/controllers/pd.py


class ComputedTorqueIntegral(Controller):
    """Computed torque with integral action in acceleration space, eq. (7)-(8).

    ``a_ref = a_d + K_D e' + K_P e + K_I z``, ``z' = e``, ``u = rnea(q, v, a_ref)``.

    Args: as :class:`Controller`; the gains are validated by Routh-Hurwitz.
    """

    TOML_TYPE = "computed-torque-integral"
    KEYS = _PD_KEYS | _INTEGRAL_KEYS | _OPTION_KEYS | MODEL_KEYS
    name = "computed torque + integral, acceleration level (eq. 7-8)"
    integral = True
    law_file = "integral"  # lapgrasp/controllers/integral.py


class ComputedTorqueTorqueIntegral(Controller):
    """Computed torque with integral action in torque space.

    ``u = rnea(q, v, a_d + K_D e' + K_P e) + tau_I``, ``tau_I' = M(q) K_I e``:
    ``tau_I`` settles at ``-d`` for a constant ``d`` whatever ``M(q)`` does.

    Args: as :class:`Controller`; the gains are validated by Routh-Hurwitz.
    """

    TOML_TYPE = "computed-torque-torque-integral"
    KEYS = _PD_KEYS | _INTEGRAL_KEYS | _OPTION_KEYS | MODEL_KEYS
    name = "computed torque + integral, torque level"
    integral = True
    law_file = "torque_integral"  # lapgrasp/controllers/torque_integral.py


class ComputedTorqueObserver(Controller):
    """Computed torque with PD that cancels a momentum observer's disturbance estimate.

    ``u = rnea(q, v, a_d + K_D e' + K_P e) - r``, ``r = K_O (M(q) v - w)``,
    ``w' = u + C(q, v)^T v - g(q) + r``: ``r`` follows the disturbance torque
    as ``r' = K_O (d - r)`` (De Luca and Mattone 2003). The observer reads the
    command as applied, so it keeps estimating correctly while saturated.

    Args: as :class:`Controller`, with ``observer_gain`` (``K_O`` [1/s]);
    ``gains.ki`` must be zero.
    """

    TOML_TYPE = "computed-torque-observer"
    KEYS = _PD_KEYS | {"observer_gain": Key("K_O per joint, the observer's rate", "1/s")} | _OPTION_KEYS | MODEL_KEYS
    name = "computed torque + momentum observer"
    integral = False
    momentum = True
    law_file = "observer"  # lapgrasp/controllers/observer.py


class AdaptiveComputedTorque(Controller):
    """Adaptive computed torque (Slotine and Li 1987) in the base parameters, optionally with an integral.

    ``s = e' + Lambda e``, ``u = Y_b(q, v, v_r, a_r) theta_b + K_D s + tau_I``,
    ``theta_b' = Gamma Y_b^T s`` (kept in a box by projection), ``tau_I' = K_I s``
    (:mod:`lapgrasp.controllers.adaptive`). The estimate starts at the base
    parameters of the controller's model; the plant may differ (a payload, a
    model error), and the law learns the difference.

    Args:
        robot: The controller's model: its base parameters are the estimate's start and its structure
            the regressor's (no mimic joints).
        lam: ``Lambda`` [1/s] > 0, scalar or per joint: ``s = 0`` is ``e' = -Lambda e``.
        kd: ``K_D`` [N m s/rad] > 0, scalar or per joint.
        gamma: ``Gamma``, the adaptation gain (``[parameter unit]^2 / (N m s)``): a scalar, one per base
            parameter (diagonal), or a symmetric positive-definite ``p_b x p_b`` matrix
            (:meth:`whitened_gain` makes one whitened along the reference; mind its rate's limit).
        ki: ``K_I`` [N m/rad] >= 0: a torque integral of ``s`` against a constant disturbance (0: none).
        bound_scale: The projection box: each base parameter stays within ``bound_scale`` times
            (its nominal magnitude + the largest nominal one) of its nominal value.
        base: The base parameters (default :meth:`lapgrasp.parameters.BaseParameters.of` the model).
        saturate, feedforward: As :class:`Controller`.

    Attributes:
        base: The :class:`~lapgrasp.parameters.BaseParameters`; ``basis`` its columns.
        theta_b0: The estimate's start; ``bounds``: ``(lo, hi)``; ``gamma``: per base parameter.
        AVERAGING_LIMIT: The largest ``rate`` x period :meth:`whitened_gain` takes without an
            :class:`~lapgrasp.exceptions.AdaptationRateWarning` (1.0).
    """

    #: rate x period up to which the whitened gain's rate holds (0.9-1.0 of it on section5-payload-adaptive)
    AVERAGING_LIMIT = 1.0
    TOML_TYPE = "adaptive-computed-torque"
    KEYS = {
        "lambda": Key("Lambda per joint: s = e' + Lambda e", "1/s"),
        "kd": Key("K_D per joint", "N m s/rad"),
        "gamma": Key("the adaptation gain: one number, or one per base parameter (this or gamma_rate)", "", None,
                     "vector"),
        "gamma_rate": Key("a gain whitened along the reference, every direction's averaged rate: achieved while "
                          "rate x the reference's period <= 1, slower beyond (AdaptationRateWarning) (this or gamma)",
                          "1/s", None, "positive"),
        "ki": Key("K_I per joint: a torque integral of s (0: none)", "N m/rad", 0.0),
        "bound_scale": Key("the projection box, in nominal magnitudes", "", 10.0, "positive"),
        "saturate": _OPTION_KEYS["saturate"],
        "feedforward": _OPTION_KEYS["feedforward"],
    } | MODEL_KEYS
    name = "adaptive computed torque (Slotine-Li)"
    integral = False
    law_file = "adaptive"  # lapgrasp/controllers/adaptive.py

    @classmethod
    def from_table(cls, table: Mapping[str, Any], model: Robot, *,
                   reference: Reference | None = None) -> Controller:
        """The adaptive law of a scenario's ``[controller]``: ``lambda``, ``kd``, ``gamma`` or ``gamma_rate``, ...

        Args:
            table: The ``[controller]`` table.
            model: The model the law computes with: its base parameters are the estimate's start.
            reference: The joint reference, which ``gamma_rate`` whitens the gain along.

        Raises:
            ScenarioError: neither or both of ``gamma`` and ``gamma_rate``, or a bad key.
        """
        cls.refuse_foreign(table)
        if ("gamma" in table) == ("gamma_rate" in table):
            raise ScenarioError(f"[controller] type {cls.TOML_TYPE!r} needs gamma or gamma_rate (one of them)")
        args = read_keys(cls.SECTION, cls.KEYS, table, model.nv)
        base = BaseParameters.of(model.model)
        if args["gamma_rate"] is not None:
            if reference is None:
                raise ControllerError("gamma_rate whitens the gain along the joint reference: pass reference=")
            gamma = cls.whitened_gain(model, reference, args["gamma_rate"], args["kd"], base=base)
        else:
            gamma = args["gamma"]
            if gamma.size == 1 and not isinstance(table["gamma"], list):
                gamma = np.full(base.size, gamma[0])
            elif gamma.size != base.size:
                raise ScenarioError(f"controller.gamma has {gamma.size} entries; the model has {base.size} base "
                                    "parameters (or give one number for all)")
        return cls(model, args["lambda"], args["kd"], gamma, ki=args["ki"], bound_scale=args["bound_scale"],
                   base=base, saturate=args["saturate"], feedforward=args["feedforward"])

    def __init__(self, robot: Robot, lam: GainLike, kd: GainLike, gamma: GainLike, ki: GainLike = 0.0,
                 bound_scale: float = 10.0, base: BaseParameters | None = None, *, saturate: bool = False,
                 feedforward: bool = False) -> None:
        self.base = base if base is not None else BaseParameters.of(robot.model)
        nb = self.base.size
        if not (np.isfinite(bound_scale) and bound_scale > 0):
            raise ControllerError(f"bound_scale must be > 0, got {bound_scale}")
        self.theta_b0 = self.base.base(physical_parameters(robot.model))
        self.gamma = _gain_matrix(gamma, nb)
        self.bound_scale = float(bound_scale)
        r = bound_scale * (np.abs(self.theta_b0) + np.abs(self.theta_b0).max())
        self.bounds = (self.theta_b0 - r, self.theta_b0 + r)
        super().__init__(robot, Gains.of(robot.nv, lam, kd, ki), saturate=saturate, feedforward=feedforward)
        self.basis = np.ascontiguousarray(self.base.index, dtype=np.int64)
        self.law_parameters = np.concatenate([self.gamma.ravel(), *self.bounds])

    @staticmethod
    def whitened_gain(robot: Robot, reference: Reference, rate: float, kd: GainLike, duration: float | None = None,
                      samples: int = 500, base: BaseParameters | None = None) -> FloatArray:
        """``Gamma = rate K_D (mean of Y_b^T Y_b along the reference)^-1``, an adaptation gain.

        With ``s ~ Y_b theta~ / K_D`` the parameter error follows ``theta~' ~ -Gamma Y_b^T Y_b theta~ / K_D``;
        *averaged* over the reference that is ``-rate theta~`` in every direction, instead of rates as far
        apart as the regressor's condition number squared. The average stands for the time-varying
        ``Y_b^T Y_b`` only while ``rate`` x the reference's period is small. Measured on
        ``section5-payload-adaptive`` (period 10 s, K_D = 20 N m s/rad), the whitened error
        ``sqrt(theta~^T Gamma^-1 theta~)`` decays over 10-60 s at 0.018, 0.046 and 0.099 1/s for rates of
        0.02, 0.05 and 0.1 1/s: 0.90-0.99 of the rate up to rate x period = 1 (``AVERAGING_LIMIT``; the
        shortfall is the finite K_D's, at K_D = 80 it is 1.00-1.03). Beyond, it follows loosely (0.16 and
        0.21 1/s at 0.15 and 0.2, its 10 s windows 0.12-0.24), peaks (0.33 at 0.3) and saturates: 0.26,
        0.21, 0.18, 0.20 and 0.17 1/s at 0.4, 0.5, 0.7, 1 and 2 1/s. K_D = 80 does not lift it (0.235 1/s
        at 0.5): the linear equation above, along the reference, has the same ceiling (its slowest Floquet
        exponent is 0.26 1/s at 0.3, 0.23 at 0.5, 0.15 at 2), set by how fast the reference turns
        ``Y_b``'s row space, not by the loop. Beyond the limit this warns.

        Args:
            robot: The controller's model.
            reference: The path it will track (``duration`` of it).
            rate: The averaged decay rate [1/s] > 0; achieved only while ``rate`` x ``duration`` <=
                ``AVERAGING_LIMIT``.
            kd: ``K_D`` [N m s/rad] (a scalar: their mean, if per joint).
            duration: The span of ``reference`` averaged over [s]; default one period of a Fourier reference,
                or 10 s.
            samples: The number of instants of the mean.
            base: The base parameters (default :meth:`lapgrasp.parameters.BaseParameters.of` the model).

        Raises:
            ControllerError: the reference does not excite every base parameter (a singular mean).

        Warns:
            AdaptationRateWarning: ``rate`` x ``duration`` (the reference's period) > ``AVERAGING_LIMIT``.
        """
        base = base if base is not None else BaseParameters.of(robot.model)
        span = duration if duration is not None else float(getattr(reference, "period", 10.0))
        W = stacked_regressor(robot.model, *reference(np.linspace(0.0, span, samples, endpoint=False)), base.index)
        G = W.T @ W / samples
        cond = np.linalg.cond(G)
        if not cond < 1e12:
            raise ControllerError(f"the reference does not excite every base parameter (mean Y^T Y has condition "
                                  f"number {cond:.3g}); use an exciting reference (type 'fourier')")
        limit = AdaptiveComputedTorque.AVERAGING_LIMIT
        if rate * span > limit:
            warnings.warn(AdaptationRateWarning(
                f"gamma_rate {rate:g} 1/s x the reference's period {span:g} s is {rate * span:.3g} > {limit:g}: "
                f"the whitened gain holds its rate only when this is small (an average), so the parameter error "
                f"will decay more slowly (0.21 1/s at 0.5 1/s on section5-payload-adaptive's reference); for the "
                f"stated rate use gamma_rate <= {limit / span:.3g} 1/s"), stacklevel=2)
        gamma = rate * float(np.mean(kd)) * np.linalg.inv(G)
        return 0.5 * (gamma + gamma.T)

    def _validate_gains(self, gains: Gains, *, allow_unstable: bool) -> None:
        for name, g in (("lam", gains.kp), ("kd", gains.kd)):
            if np.any(g <= 0):
                raise ControllerError(f"{name} must be > 0 for every joint, got {g}")
        if np.any(gains.ki < 0):
            raise ControllerError(f"ki must be >= 0 for every joint, got {gains.ki}")

    def _state_size(self, robot: Robot) -> int:
        robot._refuse_mimic("the adaptive law (Pinocchio's regressor refuses mimic joints)")
        return self.base.size + robot.nv

    def error_loops(self) -> list[tuple[str, tuple[float, float, float]]]:
        """Per joint, the sliding variable's filter ``e' = -lam e + s``: a first-order loop of rate ``lam``.

        The other mode, ``M(q) s' = -(C + K_D) s``, has rates ``K_D / M`` that move with the
        configuration; it is not held to the step here.
        """
        return [(f"joint {name!r}", (0.0, float(lam), 0.0)) for name, lam in
                zip(self.robot.joint_names, self.gains.kp, strict=True)]

    def initial_state(self, q0: FloatArray | None = None, v0: FloatArray | None = None) -> FloatArray:
        """The nominal base parameters, then ``tau_I = 0``.

        Args:
            q0: The initial position [rad] (unused: the start does not depend on it).
            v0: The initial velocity [rad/s] (unused).
        """
        return np.concatenate([self.theta_b0, np.zeros(self.n)])

    def estimate(self, z: FloatArray) -> FloatArray:
        """The base-parameter estimates ``theta_b`` of samples of the state ``z``, ``(T, p_b)``.

        Args:
            z: Samples of the law's state, ``(T, p_b + n)`` (or one sample).
        """
        return np.atleast_2d(np.asarray(z, float))[:, :self.base.size]

    def describe(self) -> str:
        """One line naming the controller and its gains."""
        g = self.gains
        diag = np.diag(self.gamma)
        full = np.any(self.gamma - np.diag(diag))
        parts = [f"lambda={_fmt(g.kp)}", f"kd={_fmt(g.kd)}",
                 "gamma=full matrix" if full else f"gamma={_fmt(diag)}"]
        if np.any(g.ki):
            parts.append(f"ki={_fmt(g.ki)}")
        return f"{self.name} ({', '.join(parts)}, {self.base.size} base parameters)"


class TaskSpaceComputedTorque(Controller):
    """Resolved-acceleration computed torque for the tip (:mod:`lapgrasp.controllers.task_space`).

    With integral action, an optional remote centre of motion and orientation, and a null-space posture.

    ``a_x = x_d'' + K_D (x_d' - x') + K_P (x_d - x) + K_I int(x_d - x)`` for the tip frame, stacked with the
    two lateral rows of the RCM error (its own PD+I) and, if asked, the orientation rows; solved for the
    joint acceleration by damped least squares, with a posture PD on the joint reference in the null
    space; then ``u = rnea(q, v, a)``.

    Args:
        robot: The controller's model, with the frames ``tip_frame`` and, for the RCM, ``shaft`` and
            ``wrist_pitch`` (the instrument axis runs from the first's origin to the second's).
        path: The task reference, a callable ``t -> (x_d, v_d, a_d)``, each ``(T, 3)`` [m, m/s, m/s^2]
            (:class:`lapgrasp.plan.TaskPath`).
        kp, kd, ki: The tip's gains [1/s^2, 1/s, 1/s^3], a scalar or one per world axis; ``ki = 0``: PD.
            Stable iff ``kp, kd > 0`` and ``kd kp > ki`` (Routh-Hurwitz, per axis).
        rcm: The trocar point [m] in the world, or ``None`` (no RCM rows).
        rcm_gains: ``(kp, kd, ki)`` of the RCM error; default the tip's (their first entries).
        orientation: A constant target rotation (3 x 3) of the tip frame in the world, or ``None``.
        orientation_gains: ``(kp, kd, ki)`` of the orientation error; default the tip's.
        posture_kp, posture_kd: The null-space posture gains on the joint reference [1/s^2, 1/s].
        damping: ``mu`` of the damped least squares, >= 0 (0: the exact pseudo-inverse, which fails at a
            singularity).
        tip_frame: The name of the tip's frame on ``robot``.
        saturate: As :class:`Controller`.
    """

    TOML_TYPE = "task-space-computed-torque"
    KEYS = {
        "kp": Key("the tip's K_P, one number or one per world axis", "1/s^2", kind="xyz"),
        "kd": Key("the tip's K_D", "1/s", kind="xyz"),
        "ki": Key("the tip's K_I (0: PD)", "1/s^3", 0.0, "xyz"),
        "rcm_gains": Key("(kp, kd, ki) of the RCM error, or one number for all three; default the tip's",
                          "1/s^2, 1/s, 1/s^3", None, "vector"),
        "orientation": Key('"initial": hold the tip\'s initial orientation (none if absent)', "", None, "text"),
        "orientation_gains": Key("(kp, kd, ki) of the orientation error, or one number for all three; default the "
                                 "tip's", "1/s^2, 1/s, 1/s^3", None, "vector"),
        "posture_kp": Key("the null-space posture's K_P per joint", "1/s^2", 25.0),
        "posture_kd": Key("the null-space posture's K_D per joint", "1/s", 10.0),
        "damping": Key("mu of the damped least squares (0: the exact pseudo-inverse)", "", 1e-3, "number"),
        "saturate": _OPTION_KEYS["saturate"],
    } | MODEL_KEYS
    name = "task-space computed torque (resolved acceleration)"
    integral = False
    law_file = "task_space"  # lapgrasp/controllers/task_space.py

    @classmethod
    def from_table(cls, table: Mapping[str, Any], model: Robot, *, reference: Reference | None = None,
                   path: Callable[[FloatArray], tuple[ArrayLike, ArrayLike, ArrayLike]] | None = None,
                   rcm: ArrayLike | None = None, tip_frame: str = "tip",
                   q0: ArrayLike | None = None) -> TaskSpaceComputedTorque:
        """The task-space law of a scenario's ``[controller]``, on the path and trocar of its ``[task]``, ``[rcm]``.

        Args:
            table: The ``[controller]`` table.
            model: The model the law computes with.
            reference: Unused: the posture's reference is the loop's joint reference.
            path: The tip's path (``[task]``, :class:`lapgrasp.plan.TaskPath`).
            rcm: The trocar point [m] (``[rcm] point``), or ``None``.
            tip_frame: The tip's frame (``[robot] tip_frame``).
            q0: The initial configuration [rad], where ``orientation = "initial"`` reads the tip's rotation.

        Raises:
            ScenarioError: a bad key, or ``orientation`` other than ``"initial"``.
        """
        cls.refuse_foreign(table)
        if "orientation" in table and table["orientation"] != "initial":
            raise ScenarioError(f'[controller] orientation must be "initial" (hold the tip\'s initial orientation), '
                                f"got {show(table['orientation'])}")
        args = read_keys(cls.SECTION, cls.KEYS, table, model.nv)
        for key in MODEL_KEYS:
            args.pop(key)
        for key in ("rcm_gains", "orientation_gains"):  # one number stands for kp, kd and ki
            if key in table and not isinstance(table[key], list):
                args[key] = np.full(3, args[key][0])
        if path is None:
            raise ControllerError("a task-space law needs path, the tip's reference t -> (x_d, v_d, a_d)")
        orientation = args.pop("orientation")
        if orientation is not None:
            if q0 is None:
                raise ControllerError('orientation = "initial" needs q0, the configuration whose tip rotation to hold')
            data = model.model.createData()
            pin.framesForwardKinematics(model.model, data, np.asarray(q0, dtype=float))
            orientation = data.oMf[model.frame_id(tip_frame)].rotation.copy()
        return cls(model, path, rcm=rcm, tip_frame=tip_frame, orientation=orientation, **args)

    def __init__(self, robot: Robot, path: Callable[[FloatArray], tuple[ArrayLike, ArrayLike, ArrayLike]],
                 kp: GainLike, kd: GainLike, ki: GainLike = 0.0,
                 rcm: ArrayLike | None = None, rcm_gains: ArrayLike | None = None,
                 orientation: ArrayLike | None = None, orientation_gains: ArrayLike | None = None,
                 posture_kp: GainLike = 25.0, posture_kd: GainLike = 10.0, damping: float = 1e-3,
                 tip_frame: str = "tip", *, saturate: bool = False) -> None:
        from . import task_space as law

        if not callable(path):
            raise ControllerError("path must be a callable t -> (x_d, v_d, a_d), such as lapgrasp.plan.TaskPath")
        self.path = path
        self.task_gains = Gains.of(3, kp, kd, ki)
        self.task_gains.validate(integral=bool(np.any(self.task_gains.ki)))
        frames = [tip_frame, law.FRAMES[1], law.FRAMES[2]]
        for name in frames[:1] + (frames[1:] if rcm is not None else []):
            if not robot.model.existFrame(name):
                from ..exceptions import FrameNotFound

                raise FrameNotFound(name, [f.name for f in robot.model.frames])
        if rcm is None and not all(robot.model.existFrame(f) for f in frames[1:]):
            frames[1:] = [tip_frame, tip_frame]  # no instrument axis: its rows are off anyway
        self.task_frames = tuple(int(robot.model.getFrameId(f)) for f in frames)
        self.tip_frame = tip_frame
        self.rcm = None if rcm is None else _point("rcm", rcm)
        tip = self.task_gains
        self.rcm_gains = _triple("rcm_gains", rcm_gains, tip)
        self.orientation = None if orientation is None else _rotation("orientation", orientation)
        self.orientation_gains = _triple("orientation_gains", orientation_gains, tip)
        if not (np.isfinite(damping) and damping >= 0):
            raise ControllerError(f"damping must be >= 0 (the least squares' mu), got {damping}")
        self.damping = float(damping)
        super().__init__(robot, Gains.of(robot.nv, posture_kp, posture_kd), saturate=saturate)
        lp = np.zeros(law.LP_SIZE)
        lp[law.LP_KP:law.LP_KP + 3] = tip.kp
        lp[law.LP_KD:law.LP_KD + 3] = tip.kd
        lp[law.LP_KI:law.LP_KI + 3] = tip.ki
        lp[law.LP_RCM_KP:law.LP_RCM_KI + 1] = self.rcm_gains
        if self.rcm is not None:
            lp[law.LP_RCM_ON] = 1.0
            lp[law.LP_TROCAR:law.LP_TROCAR + 3] = self.rcm
        if self.orientation is not None:
            lp[law.LP_ORI_ON] = 1.0
            lp[law.LP_ORI_TARGET:law.LP_ORI_TARGET + 9] = self.orientation.ravel()
        lp[law.LP_ORI_KP:law.LP_ORI_KI + 1] = self.orientation_gains
        lp[law.LP_DAMPING] = self.damping
        self.law_parameters = lp

    def error_loops(self) -> list[tuple[str, tuple[float, float, float]]]:
        """The tip's three axes, the RCM's and the orientation's loops when they are on, and the posture's."""
        tip = [(f"the tip's {axis} axis", (float(kp), float(kd), float(ki))) for axis, kp, kd, ki in
               zip("xyz", self.task_gains.kp, self.task_gains.kd, self.task_gains.ki, strict=True)]
        extra = [(what, (float(g[0]), float(g[1]), float(g[2]))) for what, g, on in
                 (("the RCM", self.rcm_gains, self.rcm is not None),
                  ("the orientation", self.orientation_gains, self.orientation is not None)) if on]
        posture = [(f"the posture of joint {name!r}", (float(kp), float(kd), 0.0)) for name, kp, kd in
                   zip(self.robot.joint_names, self.gains.kp, self.gains.kd, strict=True)]
        return tip + extra + posture

    def _state_size(self, robot: Robot) -> int:
        from . import task_space

        return task_space.NZ

    def task_reference(self, t: ArrayLike) -> FloatArray:
        """The task reference ``(x_d, v_d, a_d)`` at times ``t``, ``(T, 9)``, checked finite.

        Args:
            t: The times [s].
        """
        x, v, a = (np.atleast_2d(np.asarray(y, float)) for y in self.path(np.asarray(t, float)))
        out = np.hstack([x, v, a])
        if out.shape != (np.size(t), 9) or not np.all(np.isfinite(out)):
            raise ControllerError(f"the task path gave {out.shape} values (or non-finite ones) for {np.size(t)} "
                                  "times; it must give (x_d, v_d, a_d), each (T, 3), finite")
        return out

    def describe(self) -> str:
        """One line naming the controller, its gains and its tasks."""
        g = self.task_gains
        parts = [f"kp={_fmt(g.kp)}", f"kd={_fmt(g.kd)}"]
        if np.any(g.ki):
            parts.append(f"ki={_fmt(g.ki)}")
        if self.rcm is not None:
            parts.append("RCM at [" + ", ".join(f"{x:.4g}" for x in self.rcm) + "] m")
        if self.orientation is not None:
            parts.append("orientation")
        return f"{self.name} ({', '.join(parts)}, damping {self.damping:g})"


def _point(name: str, value: ArrayLike) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} must be a point [x, y, z] in metres, got {value!r}")
    return arr


def _triple(name: str, value: ArrayLike | None, default: Gains) -> FloatArray:
    """``(kp, kd, ki)`` of a sub-task, checked by Routh-Hurwitz; default the tip's first entries."""
    if value is None:
        return np.array([default.kp[0], default.kd[0], default.ki[0]])
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} must be (kp, kd, ki), three numbers, got {value!r}")
    Gains.of(1, *arr).validate(integral=bool(arr[2]))
    return arr


def _rotation(name: str, value: ArrayLike) -> FloatArray:
    R = np.asarray(value, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or not np.linalg.det(R) > 0:
        raise ControllerError(f"{name} must be a rotation matrix (3 x 3, orthonormal, det +1)")
    return R


def observer_estimate(controller: Controller, q: FloatArray, v: FloatArray, z: FloatArray) -> FloatArray:
    """The disturbance estimate ``r = K_O (M(q) v - w)`` [N m] of a momentum observer, per sample.

    Args:
        controller: A controller with a momentum law (:class:`ComputedTorqueObserver`).
        q: Samples of position [rad] (a result's ``q``), shape ``(T, n)``.
        v: Samples of velocity [rad/s] (a result's ``v``), shape ``(T, n)``.
        z: Samples of the observer state (a result's ``z``), shape ``(T, n)``.

    Raises:
        ControllerError: the controller has no observer.
    """
    if not controller.momentum:
        raise ControllerError(f"{type(controller).__name__} has no disturbance observer")
    q, v, z = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, z))
    model, data = controller.model, controller.data
    mv = np.array([dsymv(1.0, pin.crba(model, data, qk), vk) for qk, vk in zip(q, v, strict=True)])
    r: FloatArray = controller.ko * (mv - z)
    return r


#: Every law a scenario can name, by its ``TOML_TYPE``: the registry built from the classes (a new law is a new
#: class; the scenario reader, its checks and the generated schema follow).
CONTROLLERS: dict[str, type[Controller]] = registry(Controller)
