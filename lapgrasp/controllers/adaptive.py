"""Adaptive computed torque (Slotine and Li 1987) on the base regressor, with an optional integral.

With ``e = q_d - q``, the sliding variable ``s = e' + Lambda e``, the reference
velocity ``v_r = v_d + Lambda e`` and acceleration ``a_r = a_d + Lambda e'``:

- ``u = Y_b(q, v, v_r, a_r) theta_b + K_D s + tau_I``,
- ``theta_b' = Gamma Y_b^T s`` (``Gamma`` symmetric positive definite); a component at a bound of
  the box ``[lo, hi]`` stops moving outwards (it may pass the bound by one step's rate),
- ``tau_I' = K_I s`` (``K_I = 0``: Slotine-Li alone).

``Y_b`` is the regressor of ``M(q) a_r + C(q, v) v_r + g(q)`` in the base
parameters (:mod:`lapgrasp.parameters`). With ``V = s^T M s / 2 +
theta~^T Gamma^-1 theta~ / 2 + (tau_I + d)^T K_I^-1 (tau_I + d) / 2`` and
``M' = C + C^T``, ``V' = -s^T (K_D + D) s`` under a constant torque ``d`` (``D`` the
joints' viscous damping, when the base parameters hold it): ``s``, and
so ``e``, go to zero; the estimate reaches the truth when the reference
excites every base parameter. With a diagonal ``Gamma`` the projection (zero
rate at a bound, outwards) keeps ``V' <= -s^T K_D s`` while the truth lies
inside the box; with a full ``Gamma`` it only bounds the estimate (the proof
would need the projection in ``Gamma``'s metric).

With an integral (``K_I > 0``) under a constant ``d``, ``tau_I`` converges to
``-d`` and ``theta_b`` to the truth when ``[Y_b, I]`` is exciting; a reference
along which some regressor column is nearly constant separates them slowly.

The loop's gain arrays carry ``Lambda`` [1/s] (``kp``), ``K_D`` [N m s/rad]
(``kd``) and ``K_I`` [N m/rad] (``ki``); ``lp`` holds ``Gamma`` (``p_b x p_b``,
row by row), then ``lo`` and ``hi`` (``p_b`` each); ``z`` is ``theta_b`` (``p_b``)
then ``tau_I`` (n).
The interface is that of :mod:`lapgrasp.controllers.pd`.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis import ErrorLoop
from ..exceptions import AdaptationRateWarning, ControllerError, ScenarioError
from ..loop.core import G_KD, G_KI, G_KP, W_AD, W_AREF, W_QD, W_VD, W_VREF
from ..parameters import BaseParameters, physical_parameters, stacked_regressor
from ..schema import Key, read_keys
from .base import MODEL_KEYS, OPTION_KEYS, Controller, Gains, format_gains, gain_vector

if TYPE_CHECKING:
    from collections.abc import Mapping

    from .._typing import FloatArray
    from ..model import Robot
    from ..references import Reference
    from .base import GainLike

NZ = "base+nv"
USES_MASS = False
USES_MOMENTUM = False
USES_REGRESSOR = True
USES_TASK = False


def acceleration(q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, lp: FloatArray,
                 K: FloatArray, tw: FloatArray) -> None:
    """``a_r = a_d + Lambda e'`` [rad/s^2]; ``v_r = v_d + Lambda e`` [rad/s].

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_QD]`` (Reference position [rad]), ``w[W_VD]`` (Reference velocity [rad/s]), ``w[W_AD]`` (Reference
            acceleration [rad/s^2]), ``w[W_AREF]`` (Written: ``a_r`` [rad/s^2]), ``w[W_VREF]`` (Written: ``v_r``
            [rad/s]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KP]`` (``Lambda`` per joint [1/s]).
        q: Position [rad].
        v: Velocity [rad/s].
    """
    qd = w[W_QD]
    vd = w[W_VD]
    ad = w[W_AD]
    kp = gains[G_KP]
    a_ref = w[W_AREF]
    v_ref = w[W_VREF]
    for i in range(q.shape[0]):
        a_ref[i] = ad[i] + kp[i] * (vd[i] - v[i])
        v_ref[i] = vd[i] + kp[i] * (qd[i] - q[i])


def command(v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, Y: FloatArray, u: FloatArray) -> None:
    """``Y_b theta_b + K_D s + tau_I`` [N m], ``s = v_r - v``.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_VREF]`` (The reference velocity ``v_r`` [rad/s]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KD]`` (``K_D`` per joint [N m s/rad]).
        z: ``theta_b`` (``p_b``), then ``tau_I`` (n).
        v: Velocity [rad/s].
        Y: The base regressor ``Y_b(q, v, v_r, a_r)``, ``(n, p_b)``.
        u: Written: the command before saturation [N m].
    """
    v_ref = w[W_VREF]
    kd = gains[G_KD]
    n = v.shape[0]
    nb = Y.shape[1]
    for i in range(n):
        x = kd[i] * (v_ref[i] - v[i]) + z[nb + i]
        for b in range(nb):
            x += Y[i, b] * z[b]
        u[i] = x


def rate(u: FloatArray, q: FloatArray, v: FloatArray, z: FloatArray, w: FloatArray, gains: FloatArray, M: FloatArray,
         Y: FloatArray, lp: FloatArray, tw: FloatArray, zdot: FloatArray) -> None:
    """``theta_b' = Gamma Y_b^T s`` (projected on ``[lo, hi]``), ``tau_I' = K_I s``.

    Args:
        w: The loop's work vectors ``(W_SIZE, n)`` (rows ``W_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``w[W_VREF]`` (The reference velocity ``v_r`` [rad/s]).
        gains: ``(G_SIZE, n)``: the gains per joint (rows ``G_*`` of :mod:`lapgrasp.loop.core`); this law uses
            ``gains[G_KI]`` (``K_I`` per joint [N m/rad]).
        v: Velocity [rad/s].
        z: ``theta_b`` (``p_b``), then ``tau_I`` (n).
        Y: The base regressor ``Y_b(q, v, v_r, a_r)``, ``(n, p_b)``.
        lp: ``Gamma`` (``p_b x p_b``, row by row), then ``lo`` and ``hi`` (``p_b`` each).
        zdot: Written: the rate of ``z``.
    """
    ki = gains[G_KI]
    v_ref = w[W_VREF]
    n = v.shape[0]
    nb = Y.shape[1]
    off = nb * nb
    for b in range(nb):
        x = 0.0
        for c in range(nb):
            yts = 0.0  # (Y^T s)_c
            for i in range(n):
                yts += Y[i, c] * (v_ref[i] - v[i])
            x += lp[b * nb + c] * yts
        if (z[b] >= lp[off + nb + b] and x > 0) or (z[b] <= lp[off + b] and x < 0):
            x = 0.0
        zdot[b] = x
    for i in range(n):
        zdot[nb + i] = ki[i] * (v_ref[i] - v[i])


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
    diag = gain_vector("gamma", value, n)
    if np.any(diag <= 0):
        raise ControllerError(f"gamma must be > 0 for every base parameter, got {diag}")
    return np.diag(diag)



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
    EXAMPLE = ("section5-payload-adaptive", {}, 6.0)
    #: ``lambda`` is a Python keyword: the argument is ``lam``.
    ARGUMENTS = {"lambda": "lam"}
    #: gamma_rate whitens the gain along the reference once, in :meth:`from_table`: its gain is every point's.
    SHARED_KEYS = ("gamma_rate",)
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
        "saturate": OPTION_KEYS["saturate"],
        "feedforward": OPTION_KEYS["feedforward"],
    } | MODEL_KEYS
    name = "adaptive computed torque (Slotine-Li)"
    integral = False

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
        table = cls.refuse_foreign(table)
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
        self._made["base"] = self.base  # a point's controller has the same structure: no new decomposition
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

    def error_loops(self) -> list[ErrorLoop]:
        """Per joint, the sliding variable's filter ``e' = -lam e + s``: a first-order loop of rate ``lam``.

        The other mode, ``M(q) s' = -(C + K_D) s``, has rates ``K_D / M`` that move with the
        configuration; it is not held to the step here (its decay is Lyapunov's, whatever the gains).
        """
        return [ErrorLoop.first_order(f"joint {name!r}", float(lam)) for name, lam in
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
        parts = [f"lambda={format_gains(g.kp)}", f"kd={format_gains(g.kd)}",
                 "gamma=full matrix" if full else f"gamma={format_gains(diag)}"]
        if np.any(g.ki):
            parts.append(f"ki={format_gains(g.ki)}")
        return f"{self.name} ({', '.join(parts)}, {self.base.size} base parameters)"
