"""Reference trajectories q_d(t) with analytic velocity and acceleration.

Every reference maps a time ``t`` [s] (a float or an array of times) to
``(q, v, a)``: position [rad], velocity [rad/s] and acceleration [rad/s^2],
each of shape ``(n,)`` for a float and ``(len(t), n)`` for an array.

A reference a scenario can name declares its ``TOML_TYPE`` and ``KEYS``
(:mod:`lapgrasp.schema`) here, beside its class: the scenario reader finds it
in :data:`REFERENCES`, so a new type is one class.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from scipy.interpolate import CubicSpline

from .exceptions import ReferenceSpecError
from .schema import Declared, Key, read_keys, registry

if TYPE_CHECKING:
    from ._typing import FloatArray
    from .tremor import TremorSignal

#: What a reference's per-joint parameter may be given as; ``__post_init__`` makes it a vector of ``n``.
ArrayLike = float | Sequence[float] | np.ndarray


def _vector(name: str, value: ArrayLike, n: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1:
        raise ReferenceSpecError(f"{name} must be a scalar or a vector, got shape {arr.shape}")
    if n is not None and arr.size == 1 and n > 1:
        arr = np.full(n, arr[0])
    if n is not None and arr.size != n:
        raise ReferenceSpecError(f"{name} has {arr.size} entries; expected {n}")
    if not np.all(np.isfinite(arr)):
        raise ReferenceSpecError(f"{name} has non-finite entries: {arr}")
    return arr


class Reference(ABC, Declared):
    """Base class: a desired joint trajectory (a scenario's ``[reference]``: :class:`lapgrasp.schema.Declared`)."""

    #: Number of joints.
    n: int
    #: The per-joint parameters, for :meth:`for_joints` (empty: the reference does not broadcast).
    _PER_JOINT: tuple[str, ...] = ()
    SECTION = "reference"

    def for_joints(self, n: int) -> Reference:
        """This reference for ``n`` joints: itself, or a copy with each per-joint parameter on every joint.

        The copy is made if every per-joint parameter is one number (a scalar ``amplitude``, ``q``, ...).

        Args:
            n: The number of joints.

        Raises:
            ReferenceSpecError: the reference is for another number of joints.
        """
        if self.n == n:
            return self
        if self.n == 1 and self._PER_JOINT:
            if not is_dataclass(self):  # the copy is dataclasses.replace's
                raise TypeError(f"{type(self).__name__} has per-joint parameters (_PER_JOINT): it must be a dataclass")
            changes: dict[str, Any] = {k: np.full(n, float(np.asarray(getattr(self, k)).ravel()[0]))
                                       for k in self._PER_JOINT}
            if "n" in {f.name for f in fields(self)}:
                changes["n"] = n
            return replace(self, **changes)
        raise ReferenceSpecError(f"the reference has {self.n} joints; the plant has {n}")

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, v_d, a_d)`` at time(s) ``t``."""
        t_arr = np.asarray(t, dtype=float)
        q, v, a = self._evaluate(np.atleast_1d(t_arr))
        if t_arr.ndim == 0:
            return q[0], v[0], a[0]
        return q, v, a

    @abstractmethod
    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, v, a)`` of shape ``(len(t), n)`` at the times ``t`` (1-D)."""


@dataclass
class Sinusoid(Reference):
    """``q_d = offset + amplitude * sin(omega t + phase)`` per joint.

    The paper's reference ``q_d = 0.5 [sin t, cos t]`` is
    ``Sinusoid(amplitude=0.5, omega=1.0, phase=[0, pi/2])``.

    Args:
        amplitude: [rad] per joint (a scalar applies to all, and to a robot's every joint: see
            :meth:`Reference.for_joints`).
        omega: Angular frequency [rad/s].
        phase: [rad].
        offset: [rad].
        n: Number of joints, when every other argument is a scalar.
    """

    amplitude: ArrayLike
    omega: ArrayLike = 1.0
    phase: ArrayLike = 0.0
    offset: ArrayLike = 0.0
    n: int = 0

    _PER_JOINT = ("amplitude", "omega", "phase", "offset")
    TOML_TYPE = "sinusoid"
    KEYS = {"amplitude": Key("amplitude per joint", "rad", 0.0), "omega": Key("angular frequency", "rad/s", 1.0),
            "phase": Key("phase", "rad", 0.0), "offset": Key("offset", "rad", 0.0)}

    def __post_init__(self) -> None:
        sizes = [np.size(x) for x in (self.amplitude, self.omega, self.phase, self.offset)] + [self.n or 1]
        n = max(sizes)
        self.n = n
        self.amplitude = _vector("amplitude", self.amplitude, n)
        self.omega = _vector("omega", self.omega, n)
        self.phase = _vector("phase", self.phase, n)
        self.offset = _vector("offset", self.offset, n)

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        amplitude, omega = cast("FloatArray", self.amplitude), cast("FloatArray", self.omega)  # by __post_init__
        arg = np.outer(t, omega) + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (self.offset + amplitude * s, amplitude * omega * c, -amplitude * omega**2 * s)


def paper_reference() -> Sinusoid:
    """The paper's Section 5 reference, ``q_d(t) = 0.5 [sin t, cos t]``."""
    return Sinusoid(amplitude=0.5, omega=1.0, phase=[0.0, np.pi / 2])


@dataclass
class Constant(Reference):
    """Hold ``q`` [rad]: a set-point.

    Attributes:
        q: The set-point [rad] per joint.
    """

    q: ArrayLike

    _PER_JOINT = ("q",)
    TOML_TYPE = "constant"
    KEYS = {"q": Key("the set-point", "rad", 0.0)}

    def __post_init__(self) -> None:
        self.q = _vector("q", self.q)
        self.n = self.q.size

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        zeros = np.zeros((t.size, self.n))
        return np.broadcast_to(self.q, (t.size, self.n)).copy(), zeros, zeros.copy()


@dataclass
class MinimumJerk(Reference):
    """A point-to-point move along the quintic of least jerk.

    ``q = start + (goal - start) s(tau)``, ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``,
    ``tau = (t - t0) / duration`` clipped to [0, 1]: zero velocity and
    acceleration at both ends; ``start`` before ``t0``, ``goal`` after.

    Args:
        start, goal: [rad] per joint.
        duration: [s], > 0.
        t0: Start time [s].
    """

    start: ArrayLike
    goal: ArrayLike
    duration: float
    t0: float = 0.0

    _PER_JOINT = ("start", "goal")
    TOML_TYPE = "min-jerk"
    KEYS = {"start": Key("where the move starts", "rad"), "goal": Key("where it ends", "rad"),
            "duration": Key("how long it takes, > 0", "s", kind="positive"),
            "t0": Key("when it starts", "s", 0.0, kind="number")}

    def __post_init__(self) -> None:
        self.start = _vector("start", self.start)
        self.goal = _vector("goal", self.goal, self.start.size)
        self.n = self.start.size
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ReferenceSpecError(f"duration must be a positive number of seconds, got {self.duration}")

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        start = cast("FloatArray", self.start)  # a vector, by __post_init__
        T = float(self.duration)
        tau = np.clip((t - self.t0) / T, 0.0, 1.0)[:, None]
        inside = ((t >= self.t0) & (t <= self.t0 + T))[:, None]
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T * inside
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2 * inside
        delta = cast("FloatArray", self.goal) - start
        return start + delta * s, delta * ds, delta * dds


@dataclass
class Fourier(Reference):
    """A periodic excitation: a finite Fourier series per joint (Swevers et al. 1997).

    ``q_j(t) = offset_j + sum_l (a_jl / (w l)) sin(w l t) - (b_jl / (w l)) cos(w l t)``,
    ``w = 2 pi / period``: velocity and acceleration are analytic, and the
    trajectory repeats every ``period``. Identification's exciting trajectories
    are of this form, with coefficients that minimise the regressor's condition
    number (:func:`lapgrasp.identification.exciting_trajectory`).

    Args:
        a, b: ``(n, harmonics)`` coefficients [rad/s].
        period: [s] > 0.
        offset: [rad] per joint.
    """

    a: np.ndarray
    b: np.ndarray
    period: float
    offset: ArrayLike = 0.0

    TOML_TYPE = "fourier"
    KEYS = {"a": Key("sine coefficients, one list per joint of one per harmonic", "rad/s", kind="joint-rows"),
            "b": Key("cosine coefficients, likewise", "rad/s", kind="joint-rows"),
            "period": Key("the period, > 0", "s", kind="positive"), "offset": Key("offset per joint", "rad", 0.0)}

    def __post_init__(self) -> None:
        self.a = np.atleast_2d(np.asarray(self.a, dtype=float))
        self.b = np.atleast_2d(np.asarray(self.b, dtype=float))
        if self.a.ndim != 2 or self.a.shape != self.b.shape or not self.a.size:
            raise ReferenceSpecError(f"a and b must be (joints, harmonics) of one shape; got {self.a.shape} and "
                                     f"{self.b.shape}")
        if not (np.all(np.isfinite(self.a)) and np.all(np.isfinite(self.b))):
            raise ReferenceSpecError("a and b must be finite")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ReferenceSpecError(f"period must be a positive number of seconds, got {self.period}")
        self.n = self.a.shape[0]
        self.offset = _vector("offset", self.offset, self.n)

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        w = 2 * np.pi / float(self.period)
        wl = w * np.arange(1, self.a.shape[1] + 1)           # (L,)
        sn, cs = np.sin(t[:, None] * wl), np.cos(t[:, None] * wl)  # (T, L)
        q = self.offset + (sn / wl) @ self.a.T - (cs / wl) @ self.b.T
        v = cs @ self.a.T + sn @ self.b.T
        acc = -(sn * wl) @ self.a.T + (cs * wl) @ self.b.T
        return q, v, acc


@dataclass
class ViaPoints(Reference):
    """A C2 path through via points: a clamped cubic spline (scipy).

    Velocity is zero at the first and last point; before the first time the
    path holds the first point, after the last it holds the last.

    Args:
        times: [s], strictly increasing, at least two.
        points: [rad], shape ``(len(times), n)``.
    """

    times: ArrayLike
    points: Sequence[Sequence[float]] | np.ndarray
    _spline: CubicSpline = field(init=False, repr=False)

    TOML_TYPE = "via-points"
    KEYS = {"times": Key("the via points' times, increasing", "s", kind="vector"),
            "points": Key("one list of joint positions per time", "rad", kind="rows")}

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str | None = None) -> ViaPoints:
        """The via points a scenario's table describes, for ``n`` joints.

        Args:
            table: The table read.
            n: The number of joints, the points' length.
            section: The table's name for the messages (default :data:`SECTION`).

        Raises:
            ScenarioError: an unknown or missing key, a value of the wrong kind, or points of another length.
        """
        section = section or cls.SECTION
        kwargs = read_keys(section, cls.KEYS, table, n)
        if kwargs["points"].shape[1] != n:
            from .exceptions import ScenarioError

            raise ScenarioError(f"{section}.points[0] has {kwargs['points'].shape[1]} entries; the robot has {n} "
                                "free joints")
        return cls(**kwargs)

    def __post_init__(self) -> None:
        self.times = _vector("times", self.times)
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim == 1:
            pts = pts[:, None]
        if pts.shape[0] != self.times.size or self.times.size < 2:
            raise ReferenceSpecError(
                f"via points need at least two times and one point per time; got {self.times.size} times "
                f"and {pts.shape[0]} points"
            )
        if not np.all(np.diff(self.times) > 0):
            raise ReferenceSpecError(f"via-point times must increase strictly: {self.times}")
        if not np.all(np.isfinite(pts)):
            raise ReferenceSpecError("via points have non-finite entries")
        self.points = pts
        self.n = pts.shape[1]
        self._spline = CubicSpline(self.times, pts, bc_type="clamped")

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        times = cast("FloatArray", self.times)  # a vector, by __post_init__
        tc = np.clip(t, times[0], times[-1])
        inside = ((t >= times[0]) & (t <= times[-1]))[:, None]
        return self._spline(tc), self._spline(tc, 1) * inside, self._spline(tc, 2) * inside


#: Quintic Hermite basis in powers of s (rows: q0, h v0, h^2 a0, h^2 a1, h v1, q1; columns: s^0 ... s^5).
_QUINTIC = np.array([
    [1, 0, 0, -10, 15, -6],
    [0, 1, 0, -6, 8, -3],
    [0, 0, 0.5, -1.5, 1.5, -0.5],
    [0, 0, 0, 0.5, -1, 0.5],
    [0, 0, 0, -4, 7, -3],
    [0, 0, 0, 10, -15, 6],
])


@dataclass
class Sampled(Reference):
    """A reference given by its samples ``(q, v, a)`` at times ``t``, between them quintic Hermite polynomials.

    Between two samples, the polynomial meets all three at both ends (C2, exact at the samples).
    Before the first time it holds the first sample's position at rest, after the last the last's.

    Args:
        t: [s], strictly increasing, at least two.
        q: [rad], ``(len(t), n)``.
        v: [rad/s], ``(len(t), n)``.
        a: [rad/s^2], ``(len(t), n)``.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def __post_init__(self) -> None:
        self.t = _vector("t", self.t)
        arrays = [np.atleast_2d(np.asarray(x, dtype=float)) for x in (self.q, self.v, self.a)]
        if self.t.size < 2 or any(x.shape != arrays[0].shape or x.shape[0] != self.t.size for x in arrays):
            raise ReferenceSpecError(f"sampled q, v, a must each be (len(t), n) with at least two times; got "
                                     f"{[x.shape for x in arrays]} for {self.t.size} times")
        if not np.all(np.diff(self.t) > 0):
            raise ReferenceSpecError("sampled times must increase strictly")
        if not all(np.all(np.isfinite(x)) for x in arrays):
            raise ReferenceSpecError("sampled q, v, a have non-finite entries")
        self.q, self.v, self.a = arrays
        self.n = arrays[0].shape[1]

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        h = (self.t[k + 1] - self.t[k])[:, None]
        s = np.clip((t - self.t[k]) / h[:, 0], 0.0, 1.0)
        ends = [self.q[k], h * self.v[k], h * h * self.a[k], h * h * self.a[k + 1], h * self.v[k + 1], self.q[k + 1]]
        coef = np.einsum("ij,itn->jtn", _QUINTIC, np.stack(ends))  # power coefficients (6, T, n)
        powers = s[None, :] ** np.arange(6)[:, None]  # (6, T)
        q = np.einsum("jt,jtn->tn", powers, coef)
        d1 = np.einsum("jt,jtn->tn", np.arange(1, 6)[:, None] * powers[:5], coef[1:]) / h
        d2 = np.einsum("jt,jtn->tn", (np.arange(2, 6) * np.arange(1, 5))[:, None] * powers[:4], coef[2:]) / (h * h)
        inside = ((t >= self.t[0]) & (t <= self.t[-1]))[:, None]
        return q, d1 * inside, d2 * inside


@dataclass
class Chirp(Reference):
    """A linear frequency sweep per joint: ``q = offset + amplitude sin(phi(t))``.

    ``phi(t) = 2 pi (f0 tau + (f1 - f0) tau^2 / (2 duration))`` for ``tau = t - t0`` in
    ``[0, duration]``: the frequency ``phi' / (2 pi)`` rises linearly from ``f0`` to ``f1`` [Hz], then
    stays at ``f1``; before ``t0`` the reference holds ``offset``. Velocity and acceleration are analytic
    (``a = amplitude (phi'' cos phi - phi'^2 sin phi)``). A chirp excites a loop over a band of
    frequencies in one run: the measured frequency response of the tracking error.

    Args:
        amplitude, offset: [rad] per joint.
        f0, f1: Start and end frequency [Hz], >= 0.
        duration: The sweep's length [s], > 0.
        t0: Its start [s].
    """

    amplitude: ArrayLike
    f0: float
    f1: float
    duration: float
    offset: ArrayLike = 0.0
    t0: float = 0.0

    _PER_JOINT = ("amplitude", "offset")
    TOML_TYPE = "chirp"
    KEYS = {"amplitude": Key("amplitude per joint", "rad"), "f0": Key("start frequency, >= 0", "Hz", kind="number"),
            "f1": Key("end frequency, >= 0", "Hz", kind="number"),
            "duration": Key("the sweep's length, > 0", "s", kind="positive"),
            "offset": Key("offset per joint", "rad", 0.0), "t0": Key("when the sweep starts", "s", 0.0, kind="number")}

    def __post_init__(self) -> None:
        n = max(np.size(self.amplitude), np.size(self.offset))
        self.amplitude = _vector("amplitude", self.amplitude, n)
        self.offset = _vector("offset", self.offset, n)
        self.n = n
        for name in ("f0", "f1"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ReferenceSpecError(f"{name} must be a frequency >= 0 Hz, got {getattr(self, name)}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ReferenceSpecError(f"duration must be a positive number of seconds, got {self.duration}")
        if not np.isfinite(self.t0):
            raise ReferenceSpecError(f"t0 must be a finite time, got {self.t0}")

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        T, f0, f1 = float(self.duration), float(self.f0), float(self.f1)
        tau = np.clip(t - self.t0, 0.0, None)
        sweep = np.minimum(tau, T)  # the sweep's own time; past it the frequency stays f1
        phi = 2 * np.pi * (f0 * sweep + (f1 - f0) * sweep**2 / (2 * T) + f1 * (tau - sweep))
        dphi = 2 * np.pi * (f0 + (f1 - f0) * sweep / T)
        ddphi = np.where((tau > 0) & (tau < T), 2 * np.pi * (f1 - f0) / T, 0.0)
        started = (t >= self.t0)[:, None]
        sn, cs = np.sin(phi)[:, None], np.cos(phi)[:, None]
        A = cast("FloatArray", self.amplitude)  # a vector, by __post_init__
        return (self.offset + A * sn, A * cs * dphi[:, None] * started,
                A * (cs * ddphi[:, None] - sn * dphi[:, None] ** 2) * started)


@dataclass
class TremorReference(Reference):
    """A reference perturbed by the surgeon's hand tremor, as in teleoperation.

    ``q_d = base(t) + tremor(t)``, with the analytic derivatives of both.

    Args:
        base: The intended reference.
        tremor: A :class:`lapgrasp.tremor.TremorSignal` in rad. Hand tremor is 50-200 um RMS at
            the tool (domain notes): 3-10 mrad at the 19 mm between the grasper's pitch axis and tip.
    """

    base: Reference
    tremor: TremorSignal

    def __post_init__(self) -> None:
        if self.tremor.n != self.base.n:
            raise ReferenceSpecError(f"the tremor is for {self.tremor.n} joints; the reference has {self.base.n}")
        self.n = self.base.n

    def _evaluate(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        q, v, a = self.base(t)
        x, dx, ddx = self.tremor(t)
        return q + x, v + dx, a + ddx


def references() -> dict[str, type[Reference]]:
    """Every reference a scenario can name, by its ``TOML_TYPE`` (subclasses anywhere, once imported)."""
    return registry(Reference)  # type: ignore[type-abstract]  # only its subclasses are read (python/mypy#4717)
