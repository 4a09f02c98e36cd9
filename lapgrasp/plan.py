"""Motion planning in task space: the instrument tip's path x(t) in the world, through a trocar.

A laparoscopic instrument enters the body through a trocar in the abdominal
wall, which is the remote centre of motion: the shaft pivots about it, and the
tip lies on the shaft's axis, so the *insertion depth* is

    d(t) = |x(t) - p_trocar|                                             [m]

and the tip is inside the body while ``(x(t) - p_trocar) . n > 0``, ``n`` the
unit entry direction (the wall is the plane through the trocar with normal
``n``, pointing into the body).

A :class:`TaskPath` is a chain of rest-to-rest segments, each timed by the
minimum-jerk profile

    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,    tau = (t - t0) / T in [0, 1]

(Flash and Hogan 1985; :class:`lapgrasp.references.MinimumJerk` in joint
space): a :class:`Line` between via points, an :class:`Arc` (or a full circle)
parametrised by arc length ``L s(tau)``, and a :class:`Dwell` that holds.
Velocity and acceleration are zero at every segment's ends, so the path is
continuous up to acceleration, and x, v, a are analytic (the arc's include the
centripetal term). Each segment's duration respects the tip speed and
acceleration limits (:func:`min_jerk_duration`).

The main flow reads as a sentence::

    path = suturing_path(trocar, entry_direction)          # checked against depth range and wall
    x, v, a = path(t)                                       # (T, 3) each [m], [m/s], [m/s^2]
    teleoperated = path.with_tremor(tip_tremor(seed=1))     # + physiological hand tremor
    teleoperated.check(trocar, DEPTH_RANGE, wall_normal=entry_direction)

or by hand: ``TaskPath.start_at(p).line_to(q).dwell(0.5).arc(centre, normal)``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np

from . import limits, schema
from .exceptions import NameNotFound, PlanError, ScenarioError
from .tremor import TremorSignal

if TYPE_CHECKING:
    from collections.abc import Mapping

    from ._typing import FloatArray

#: What a point or a direction may be given as; ``__post_init__`` makes it an array.
ArrayLike = float | Sequence[float] | np.ndarray

#: Default tip speed limit [m/s]. Surgical tip speeds are of the order of 10-50 mm/s; motion-analysis studies of
#: laparoscopic skill count tip-speed peaks above 2, 5 and 10 cm/s as the notable events (Surg Endosc 32(4), 2018,
#: doi 10.1007/s00464-017-5873-6, table 2). 30 mm/s sits in that range: a deliberate, not a hurried, move.
V_MAX = 0.03
#: Default insertion-depth range [m] of :func:`suturing_path`: the tip 0.15-0.20 m beyond the trocar. A project
#: choice, not a clinical bound: it keeps about 0.15 m of a 0.35 m shaft (domain notes, section 3) outside the
#: trocar for the housing and the arm, and the default task lies inside it with margin.
DEPTH_RANGE = (0.15, 0.20)
#: Default per-axis tremor amplitude ``A0`` [m] of :func:`tip_tremor`: with the tremor model's 30 % amplitude
#: modulation the 3-D RMS is about 0.19 mm, inside the 144-285 um that Wells et al. (IEEE SMC 2013) measured at
#: the tool (domain notes, section 4).
TIP_TREMOR_AMPLITUDE = 1.5e-4
#: The largest tremor bound per axis [m] :meth:`TaskPath.with_tremor` accepts: 50 times physiological. Larger is
#: almost surely a unit slip (mm given as m).
TREMOR_BOUND_LIMIT = 0.01
#: Grid step [s] of :meth:`TaskPath.check`, on top of each segment's ends and analytic extremes.
CHECK_STEP = 1e-3
#: Peak speed of a rest-to-rest minimum-jerk move of length L in time T, in units of L / T: max s'(tau) = s'(1/2).
PEAK_SPEED_FACTOR = 15.0 / 8.0
#: Peak acceleration of a straight minimum-jerk move, in units of L / T^2: |s''| at tau = (3 -+ sqrt 3) / 6.
PEAK_ACCELERATION_FACTOR = 10.0 / math.sqrt(3.0)

_ROUNDING = 1e-12  # [m] a limit crossed by less than this is rounding, not a violation
_BISECTIONS = 60


def _profile(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of the minimum-jerk profile at ``tau`` in [0, 1]."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def _profile_inverse(s: np.ndarray) -> np.ndarray:
    """``tau`` with ``s(tau) = s`` (s is increasing on [0, 1]): bisection, to rounding."""
    s = np.asarray(s, dtype=float)
    lo, hi = np.zeros_like(s), np.ones_like(s)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = _profile(mid)[0] < s
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return cast("FloatArray", 0.5 * (lo + hi))


def _acceleration_factor(turn: float) -> float:
    """``P = max_tau sqrt(s''^2 + turn^2 s'^4)``, the peak acceleration of a minimum-jerk move in units of L / T^2.

    The move is along an arc of length L and radius r, ``turn = L / r`` (0 for a line): its peak acceleration
    is ``P L / T^2``, tangential ``L s'' / T^2`` and centripetal ``(L s' / T)^2 / r``.
    """
    if turn == 0:
        return PEAK_ACCELERATION_FACTOR

    def f(tau: np.ndarray) -> np.ndarray:
        _, ds, dds = _profile(tau)
        return cast("FloatArray", np.hypot(dds, turn * ds**2))

    grid = np.linspace(0.0, 1.0, 2001)
    k = int(np.argmax(f(grid)))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    golden = (math.sqrt(5.0) - 1) / 2
    for _ in range(80):  # golden section on the bracket around the grid's maximum
        a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
        if f(np.array(a)) > f(np.array(b)):
            hi = b
        else:
            lo = a
    return float(max(f(np.array(0.5 * (lo + hi))), f(grid).max()))


def min_jerk_duration(length: float, v_max: float = V_MAX, a_max: float | None = None, min_duration: float = 0.0,
                      *, radius: float = math.inf) -> float:
    """The shortest duration [s] of a rest-to-rest minimum-jerk move that respects the tip limits.

    ``T = max(T_min, 15/8 L / v_max, sqrt(P L / a_max))``: the peak speed of the move is ``15/8 L / T`` (at mid
    time) and its peak acceleration ``P L / T^2``, with ``P = 10 / sqrt(3) ~ 5.7735`` on a line and, on an arc of
    radius r, ``P = max_tau sqrt(s''^2 + (L / r)^2 s'^4)``, which adds the centripetal ``v^2 / r``.

    Args:
        length: L, the path length of the move [m], >= 0.
        v_max: Tip speed limit [m/s], > 0.
        a_max: Tip acceleration limit [m/s^2], > 0, or ``None`` for none.
        min_duration: ``T_min`` [s], >= 0.
        radius: r [m] of an arc; ``inf`` for a line.

    Raises:
        PlanError: a negative length or radius, or a limit that is not positive.
    """
    _check_limits(v_max, a_max, min_duration)
    if not (math.isfinite(length) and length >= 0):
        raise PlanError(f"length must be a finite number of metres >= 0, got {length}")
    if not radius > 0:
        raise PlanError(f"radius must be > 0 m (inf for a line), got {radius}")
    duration = max(float(min_duration), PEAK_SPEED_FACTOR * length / v_max)
    if a_max is not None and length > 0:
        duration = max(duration, math.sqrt(_acceleration_factor(length / radius) * length / a_max))
    return duration


def _check_limits(v_max: float, a_max: float | None, min_duration: float) -> None:
    if not (isinstance(v_max, int | float) and math.isfinite(v_max) and v_max > 0):
        raise PlanError(f"v_max must be a positive tip speed in m/s (e.g. {V_MAX}), got {v_max!r}")
    if a_max is not None and not (isinstance(a_max, int | float) and math.isfinite(a_max) and a_max > 0):
        raise PlanError(f"a_max must be a positive tip acceleration in m/s^2, or None for no limit; got {a_max!r}")
    if not (isinstance(min_duration, int | float) and math.isfinite(min_duration) and min_duration >= 0):
        raise PlanError(f"min_duration must be a number of seconds >= 0, got {min_duration!r}")


def _point(name: str, value: ArrayLike) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise PlanError(f"{name} must be a finite point or vector in R^3 [m], got {value!r}")
    return arr


def _unit(name: str, value: ArrayLike) -> np.ndarray:
    arr = _point(name, value)
    norm = float(np.linalg.norm(arr))
    if norm < 1e-12:
        raise PlanError(f"{name} must be a non-zero direction, got {value!r}")
    unit: np.ndarray = arr / norm
    return unit


def _perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector normal to the unit ``u``: the world axis least aligned with ``u``, made orthogonal to it.

    That is x for a vertical ``u``.
    """
    axis = np.eye(3)[int(np.argmin(np.abs(u)))]
    w = axis - (axis @ u) * u
    return cast("FloatArray", w / np.linalg.norm(w))


def _duration(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise PlanError(f"segment {name!r}: duration must be a positive number of seconds, got {value!r}")
    return float(value)


def _stationary_angles(b: float, c: float, angle: float) -> np.ndarray:
    """The ``theta`` between 0 and ``angle`` where ``b cos(theta) + c sin(theta)`` is stationary."""
    lo, hi = min(0.0, angle), max(0.0, angle)
    first = math.atan2(c, b)
    ks = np.arange(math.floor((lo - first) / math.pi), math.ceil((hi - first) / math.pi) + 1)
    theta = first + ks * math.pi
    return theta[(theta > lo) & (theta < hi)]


@dataclass(kw_only=True)
class Segment(ABC):
    """Base class: one rest-to-rest piece of a :class:`TaskPath`, from ``t0`` for ``duration`` [s].

    Attributes:
        name: For plots and error messages.
        t0: Start time [s].
        duration: [s], > 0.
    """

    name: str
    t0: float
    duration: float
    #: ``"line"``, ``"arc"`` or ``"dwell"``.
    kind: ClassVar[str]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise PlanError(f"a segment's name must be a non-empty string, got {self.name!r}")
        if not (isinstance(self.t0, int | float) and math.isfinite(self.t0)):
            raise PlanError(f"segment {self.name!r}: t0 must be a finite time in s, got {self.t0!r}")
        self.t0 = float(self.t0)
        self.duration = _duration(self.name, self.duration)

    @property
    def t1(self) -> float:
        """End time [s]."""
        return self.t0 + self.duration

    @property
    @abstractmethod
    def start(self) -> np.ndarray:
        """The tip at ``t0`` [m]."""

    @property
    @abstractmethod
    def end(self) -> np.ndarray:
        """The tip at ``t1`` [m]."""

    @property
    @abstractmethod
    def length(self) -> float:
        """Path length [m]."""

    @property
    def peak_speed(self) -> float:
        """``15/8 L / T`` [m/s]."""
        return PEAK_SPEED_FACTOR * self.length / self.duration

    @property
    def peak_acceleration(self) -> float:
        """``P L / T^2`` [m/s^2] (:func:`min_jerk_duration`)."""
        return 0.0

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, v, a)`` of shape ``(len(t), 3)`` at the times ``t`` [s] (1-D).

        The start before ``t0``, the end after ``t1``, at rest.

        Args:
            t: The times [s], 1-D.
        """
        tau = np.clip((np.asarray(t, dtype=float) - self.t0) / self.duration, 0.0, 1.0)
        s, ds, dds = _profile(tau)  # s' and s'' vanish at tau = 0 and 1: at rest outside [t0, t1]
        return self._evaluate(s[:, None], ds[:, None] / self.duration, dds[:, None] / self.duration**2)

    @abstractmethod
    def _evaluate(self, s: FloatArray, ds: FloatArray, dds: FloatArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, v, a)`` from the profile ``s`` and its time derivatives, each ``(T, 1)``."""

    def _critical_times(self, trocar: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Times inside the segment where the depth or the wall distance may be extreme (the ends aside).

        The depth is ``|x - trocar|``, the wall distance ``(x - trocar) . normal``.
        """
        return np.empty(0)


@dataclass(kw_only=True)
class Line(Segment):
    """A straight move ``x = start + (goal - start) s(tau)`` [m].

    Attributes:
        name, t0, duration: See :class:`Segment`.
        start_point: The tip at ``t0`` [m].
        goal: The tip at ``t1`` [m], not ``start_point``.
    """

    start_point: ArrayLike
    goal: ArrayLike
    kind: ClassVar[str] = "line"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.start_point = _point(f"segment {self.name!r}: start_point", self.start_point)
        self.goal = _point(f"segment {self.name!r}: goal", self.goal)
        if self.length == 0:
            raise PlanError(f"segment {self.name!r}: a line from a point to itself; use dwell(...) to hold")

    @property
    def start(self) -> np.ndarray:
        """The tip at ``t0``: ``start_point`` [m]."""
        return cast("FloatArray", self.start_point)  # a point, by __post_init__

    @property
    def end(self) -> np.ndarray:
        """The tip at ``t1``: ``goal`` [m]."""
        start, goal = cast("FloatArray", self.start_point), cast("FloatArray", self.goal)
        return start + (goal - start) * 1.0  # the formula at s = 1, bit for bit

    @property
    def length(self) -> float:
        """``|goal - start_point|`` [m]."""
        return float(np.linalg.norm(cast("FloatArray", self.goal) - cast("FloatArray", self.start_point)))

    @property
    def peak_acceleration(self) -> float:
        """``10 / sqrt(3) L / T^2`` [m/s^2]."""
        return PEAK_ACCELERATION_FACTOR * self.length / self.duration**2

    def _evaluate(self, s: FloatArray, ds: FloatArray, dds: FloatArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = cast("FloatArray", self.start_point)
        delta = cast("FloatArray", self.goal) - start
        return start + delta * s, delta * ds, delta * dds

    def _critical_times(self, trocar: np.ndarray, normal: np.ndarray) -> np.ndarray:
        start = cast("FloatArray", self.start_point)
        delta, w = cast("FloatArray", self.goal) - start, start - trocar
        s = -(w @ delta) / (delta @ delta)  # the closest point to the trocar; the wall distance is linear in s
        if not 0 < s < 1:
            return np.empty(0)
        times: np.ndarray = self.t0 + self.duration * _profile_inverse(np.array([s]))
        return times


@dataclass(kw_only=True)
class Arc(Segment):
    """A circular arc (or full circle) about ``centre`` in the plane normal to ``normal``, from ``start_point``.

    ``x = centre + r (cos(theta) e1 + sin(theta) e2)``, ``theta = angle s(tau)``, with ``e1`` from the centre to
    the start point and ``e2 = normal x e1`` (the arc turns right-handed about ``normal`` for a positive angle).
    The arc length is ``r |angle| s(tau)``; ``v = r theta' t_hat``, ``a = r theta'' t_hat - r theta'^2 e_r``.

    Args:
        name, t0, duration: See :class:`Segment`.
        centre: [m].
        normal: The plane's normal (any length; made exactly orthogonal to ``start_point - centre``).
        start_point: [m], on the circle: within 1e-9 rad of the plane through the centre.
        angle: [rad], non-zero; ``2 pi`` is a full circle.
    """

    centre: ArrayLike
    normal: ArrayLike
    start_point: ArrayLike
    angle: float = 2 * math.pi
    kind: ClassVar[str] = "arc"
    _e1: np.ndarray = field(init=False, repr=False)
    _e2: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"segment {self.name!r}"
        self.centre = _point(f"{where}: centre", self.centre)
        normal = _unit(f"{where}: normal", self.normal)
        self.start_point = _point(f"{where}: start_point", self.start_point)
        if not (isinstance(self.angle, int | float) and math.isfinite(self.angle) and self.angle != 0):
            raise PlanError(f"{where}: angle must be a non-zero number of radians (2 pi for a circle), "
                            f"got {self.angle!r}")
        self.angle = float(self.angle)
        radial = self.start_point - self.centre
        radius = float(np.linalg.norm(radial))
        if radius < 1e-9:
            raise PlanError(f"{where}: the start point is the centre; start the arc on its circle")
        e1 = radial / radius
        off = float(e1 @ normal)
        if abs(off) > 1e-9:
            raise PlanError(f"{where}: the start point is {abs(off) * radius:.3g} m off the arc's plane (through the "
                            "centre, normal to 'normal'); move the centre, tilt the normal, or line_to(...) a point "
                            "of the circle first")
        normal = normal - off * e1
        self.normal = normal / np.linalg.norm(normal)
        self._e1, self._e2 = e1, np.cross(self.normal, e1)

    @property
    def radius(self) -> float:
        """[m]."""
        return float(np.linalg.norm(cast("FloatArray", self.start_point) - cast("FloatArray", self.centre)))

    @property
    def start(self) -> np.ndarray:
        """The tip at ``t0``: ``start_point`` [m]."""
        return cast("FloatArray", self.start_point)  # a point, by __post_init__

    @property
    def end(self) -> np.ndarray:
        """The tip at ``t1``, ``angle`` along the circle [m]."""
        x: FloatArray = self._evaluate(np.ones((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))[0][0]
        return x

    @property
    def length(self) -> float:
        """``r |angle|`` [m]."""
        return self.radius * abs(self.angle)

    @property
    def peak_acceleration(self) -> float:
        """``P L / T^2`` [m/s^2], the centripetal acceleration included (:func:`min_jerk_duration`)."""
        return _acceleration_factor(abs(self.angle)) * self.length / self.duration**2

    def _evaluate(self, s: FloatArray, ds: FloatArray, dds: FloatArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        theta, dtheta, ddtheta = self.angle * s, self.angle * ds, self.angle * dds
        c, sn, r = np.cos(theta), np.sin(theta), self.radius
        radial = c * self._e1 + sn * self._e2
        tangent = -sn * self._e1 + c * self._e2
        return self.centre + r * radial, r * dtheta * tangent, r * ddtheta * tangent - r * dtheta**2 * radial

    def _critical_times(self, trocar: np.ndarray, normal: np.ndarray) -> np.ndarray:
        # depth^2 and wall distance are both  A + B cos(theta) + C sin(theta)  along the arc
        w, r = cast("FloatArray", self.centre) - trocar, self.radius
        theta = np.concatenate([_stationary_angles(w @ self._e1, w @ self._e2, self.angle),
                                _stationary_angles(r * normal @ self._e1, r * normal @ self._e2, self.angle)])
        times: np.ndarray = self.t0 + self.duration * _profile_inverse(theta / self.angle)
        return times


@dataclass(kw_only=True)
class Dwell(Segment):
    """Hold ``point`` [m] for ``duration`` (a grasp, a pause to aim).

    Attributes:
        name, t0, duration: See :class:`Segment`.
        point: Where the tip rests [m].
    """

    point: ArrayLike
    kind: ClassVar[str] = "dwell"

    def __post_init__(self) -> None:
        super().__post_init__()
        self.point = _point(f"segment {self.name!r}: point", self.point)

    @property
    def start(self) -> np.ndarray:
        """``point`` [m]."""
        return cast("FloatArray", self.point)  # a point, by __post_init__

    @property
    def end(self) -> np.ndarray:
        """``point`` [m]."""
        return cast("FloatArray", self.point)

    @property
    def length(self) -> float:
        """Zero."""
        return 0.0

    def _evaluate(self, s: FloatArray, ds: FloatArray, dds: FloatArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        zeros = np.zeros((s.shape[0], 3))
        return cast("FloatArray", self.point) + zeros, zeros, zeros.copy()


@dataclass
class PathCheck:
    """What :meth:`TaskPath.check` found on a path it accepted (extremes of the tremor-free path).

    Attributes:
        depth_min, depth_max: Extremes of ``|x - trocar|`` [m].
        depth_min_time, depth_max_time: When the path reaches them [s].
        wall_clearance: The least ``(x - trocar) . n`` [m], the tip's distance inside the wall.
        wall_clearance_time: When the path reaches it [s].
        margin: The tremor's worst-case displacement [m] the limits were tightened by (0 without tremor).
        samples: How many times were evaluated.
    """

    depth_min: float
    depth_min_time: float
    depth_max: float
    depth_max_time: float
    wall_clearance: float
    wall_clearance_time: float
    margin: float
    samples: int


@dataclass
class TaskPath:
    """A piecewise, rest-to-rest path of the instrument tip in the world: ``path(t) -> (x, v, a)``.

    Build it with :meth:`start_at` and the chained :meth:`line_to`, :meth:`arc`, :meth:`dwell` (each returns a
    new path), or :func:`suturing_path`. Every segment's duration is :func:`min_jerk_duration` of its length:
    ``T = max(T_min, 15/8 L / v_max, sqrt(P L / a_max))``; a path built from segments directly is refused if one
    breaks ``v_max`` or ``a_max``. Before ``t0`` the tip rests at ``start``, after the end at the last point.

    Args:
        start: The tip at ``t0`` [m].
        segments: Contiguous in time and space (each starts where and when the previous ends, to 1e-12).
        v_max: Tip speed limit [m/s] (default 30 mm/s: :data:`V_MAX`).
        a_max: Tip acceleration limit [m/s^2], or ``None`` for none.
        min_duration: ``T_min`` [s] of the segments that :meth:`line_to` and :meth:`arc` add.
        t0: Start time [s].
        tremor: A :class:`~lapgrasp.tremor.TremorSignal` with ``n = 3`` [m] added to x, v, a
            (:meth:`with_tremor`), or ``None``.
    """

    start: ArrayLike
    segments: tuple[Segment, ...] = ()
    v_max: float = V_MAX
    a_max: float | None = None
    min_duration: float = 0.0
    t0: float = 0.0
    tremor: TremorSignal | None = None
    #: Dimension of x: the reference protocol's ``n``.
    n: ClassVar[int] = 3

    def __post_init__(self) -> None:
        self.start = _point("start", self.start)
        _check_limits(self.v_max, self.a_max, self.min_duration)
        if not (isinstance(self.t0, int | float) and math.isfinite(self.t0)):
            raise PlanError(f"t0 must be a finite time in s, got {self.t0!r}")
        self.segments = tuple(self.segments)
        t, x = float(self.t0), self.start
        for seg in self.segments:
            if not isinstance(seg, Segment):
                raise PlanError(f"segments must be Line, Arc or Dwell, got {type(seg).__name__}")
            if abs(seg.t0 - t) > 1e-12 * max(1.0, abs(t)):
                raise PlanError(f"segment {seg.name!r} starts at t = {seg.t0} s, not where the path before it ends "
                                f"({t} s); build paths with start_at(...).line_to(...) to chain the times")
            if np.linalg.norm(seg.start - x) > 1e-12:
                raise PlanError(f"segment {seg.name!r} starts at {seg.start.tolist()} m, "
                                f"{np.linalg.norm(seg.start - x):.3g} m from where the path before it ends "
                                f"({x.tolist()} m); start it at the previous end")
            if seg.peak_speed > self.v_max * (1 + 1e-9):
                raise PlanError(f"segment {seg.name!r} peaks at {seg.peak_speed:.4g} m/s, over v_max = {self.v_max} "
                                f"m/s; give it at least {PEAK_SPEED_FACTOR * seg.length / self.v_max:.4g} s")
            if self.a_max is not None and seg.peak_acceleration > self.a_max * (1 + 1e-9):
                raise PlanError(f"segment {seg.name!r} peaks at {seg.peak_acceleration:.4g} m/s^2, over a_max = "
                                f"{self.a_max} m/s^2; lengthen it (min_jerk_duration gives the least duration)")
            t, x = seg.t1, seg.end
        if self.tremor is not None:
            _check_tremor(self.tremor)

    # -- building ---------------------------------------------------------------------------------------------

    @classmethod
    def start_at(cls, point: ArrayLike, *, v_max: float = V_MAX, a_max: float | None = None,
                 min_duration: float = 0.0, t0: float = 0.0) -> TaskPath:
        """An empty path resting at ``point`` [m] from ``t0`` [s]; the limits apply to what is added to it.

        Args:
            point: The tip [m].
            v_max: Tip speed limit [m/s].
            a_max: Tip acceleration limit [m/s^2], or ``None`` for none.
            min_duration: ``T_min`` [s] of the segments added.
            t0: Start time [s].
        """
        return cls(start=point, v_max=v_max, a_max=a_max, min_duration=min_duration, t0=t0)

    def line_to(self, goal: ArrayLike, *, name: str | None = None, min_duration: float | None = None) -> TaskPath:
        """This path, then a straight move to ``goal`` [m].

        It takes ``T = max(T_min, 15/8 L / v_max, sqrt(5.7735 L / a_max))``, ``T_min`` = ``min_duration`` or the
        path's.

        Args:
            goal: Where the tip goes [m].
            name: The segment's name (default ``line <i>``).
            min_duration: ``T_min`` [s] (default the path's).

        Raises:
            PlanError: ``goal`` is not a point, or is where the path already is.
        """
        goal = _point("goal", goal)
        length = float(np.linalg.norm(goal - self.end))
        name = name or f"line {len(self.segments)}"
        if length == 0:
            raise PlanError(f"segment {name!r}: line_to the point the path is already at; use dwell(...) to hold")
        duration = min_jerk_duration(length, self.v_max, self.a_max, self._floor(min_duration))
        return self._append(Line(name=name, t0=self.end_time, duration=duration, start_point=self.end, goal=goal))

    def arc(self, centre: ArrayLike, normal: ArrayLike, angle: float = 2 * math.pi, *, name: str | None = None,
            min_duration: float | None = None) -> TaskPath:
        """This path, then an arc of ``angle`` [rad] (default a full circle) about ``centre`` [m].

        The arc lies in the plane through ``centre`` normal to ``normal``, from the path's end, which must lie in
        that plane. Timed like :meth:`line_to` on the arc length ``L = r |angle|``, the acceleration limit
        including ``v^2 / r``.

        Args:
            centre: The circle's centre [m].
            normal: The plane's normal (any length).
            angle: [rad], non-zero; ``2 pi`` is a full circle.
            name: The segment's name (default ``arc <i>``).
            min_duration: ``T_min`` [s] (default the path's).

        Raises:
            PlanError: the arc cannot be made (see :class:`Arc`).
        """
        name = name or f"arc {len(self.segments)}"
        radius = float(np.linalg.norm(self.end - _point("centre", centre)))
        length = radius * abs(angle) if isinstance(angle, int | float) and math.isfinite(angle) else 0.0
        duration = (min_jerk_duration(length, self.v_max, self.a_max, self._floor(min_duration), radius=radius)
                    if length > 0 else 1.0)  # a zero radius or angle: the Arc refuses it, with the message
        return self._append(Arc(name=name, t0=self.end_time, duration=duration, centre=centre, normal=normal,
                                start_point=self.end, angle=angle))

    def dwell(self, duration: float, *, name: str | None = None) -> TaskPath:
        """This path, then a hold of ``duration`` [s] at its end.

        Args:
            duration: [s], > 0.
            name: The segment's name (default ``dwell <i>``).
        """
        name = name or f"dwell {len(self.segments)}"
        return self._append(Dwell(name=name, t0=self.end_time, duration=duration, point=self.end))

    def through(self, points: Sequence[ArrayLike], *, dwell: float = 0.0, names: Sequence[str] | None = None
                ) -> TaskPath:
        """This path, then straight moves through the via ``points`` [m] in turn, resting ``dwell`` [s] at each.

        Args:
            points: The via points [m].
            dwell: The rest at each [s], >= 0 (0: none).
            names: One segment name per point (default ``line <i>``).

        Raises:
            PlanError: names that are not one per point, a negative dwell, or a move :meth:`line_to` refuses.
        """
        points = list(points)
        if names is not None and len(names) != len(points):
            raise PlanError(f"through: {len(names)} names for {len(points)} points; give one name per point")
        if not (isinstance(dwell, int | float) and math.isfinite(dwell) and dwell >= 0):
            raise PlanError(f"through: dwell must be a number of seconds >= 0, got {dwell!r}")
        path = self
        for i, p in enumerate(points):
            name = names[i] if names is not None else None
            path = path.line_to(p, name=name)
            if dwell > 0:
                path = path.dwell(dwell, name=f"{path.segments[-1].name} (hold)")
        return path

    def with_tremor(self, signal: TremorSignal | None) -> TaskPath:
        """This path with ``signal`` added to x, v and a: the teleoperated reference.

        Args:
            signal: A 3-D :class:`~lapgrasp.tremor.TremorSignal` [m], e.g. :func:`tip_tremor`; ``None`` removes
                the tremor.

        Raises:
            PlanError: a signal that is not 3-D, or larger than :data:`TREMOR_BOUND_LIMIT` per axis.
        """
        return replace(self, tremor=signal)

    @property
    def nominal(self) -> TaskPath:
        """This path without tremor."""
        return replace(self, tremor=None) if self.tremor is not None else self

    def _floor(self, min_duration: float | None) -> float:
        return self.min_duration if min_duration is None else min_duration

    def _append(self, segment: Segment) -> TaskPath:
        return replace(self, segments=(*self.segments, segment))

    # -- what it is -------------------------------------------------------------------------------------------

    @property
    def end(self) -> np.ndarray:
        """The tip at the end [m]."""
        return self.segments[-1].end if self.segments else cast("FloatArray", self.start)

    @property
    def end_time(self) -> float:
        """[s]."""
        return self.segments[-1].t1 if self.segments else float(self.t0)

    @property
    def duration(self) -> float:
        """From ``t0`` to the end [s]."""
        return self.end_time - self.t0

    @property
    def times(self) -> np.ndarray:
        """The segment boundaries [s]: ``t0``, then each segment's end."""
        return np.array([float(self.t0)] + [seg.t1 for seg in self.segments])

    @property
    def length(self) -> float:
        """Path length [m] (tremor-free)."""
        return float(sum(seg.length for seg in self.segments))

    @property
    def peak_speed(self) -> float:
        """The largest tip speed [m/s] of the tremor-free path: ``max 15/8 L / T`` over the segments."""
        return max((seg.peak_speed for seg in self.segments), default=0.0)

    @property
    def peak_acceleration(self) -> float:
        """The largest tip acceleration [m/s^2] of the tremor-free path (centripetal included)."""
        return max((seg.peak_acceleration for seg in self.segments), default=0.0)

    def segment(self, name: str) -> Segment:
        """The segment called ``name``.

        Args:
            name: The segment's name.

        Raises:
            NameNotFound: no segment has that name.
        """
        for seg in self.segments:
            if seg.name == name:
                return seg
        raise NameNotFound("segment", name, [seg.name for seg in self.segments])

    def segment_at(self, t: float) -> Segment | None:
        """The segment running at time ``t`` [s] (the later one at a boundary); ``None`` for an empty path.

        Args:
            t: The time [s].
        """
        if not self.segments:
            return None
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.segments[min(max(i, 0), len(self.segments) - 1)]

    # -- evaluating -------------------------------------------------------------------------------------------

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, v, a)`` at time(s) ``t`` [s]: [m], [m/s], [m/s^2], the tremor included.

        Each is ``(3,)`` for a float and ``(len(t), 3)`` for an array.
        """
        t_arr = np.asarray(t, dtype=float)
        times = np.atleast_1d(t_arr).ravel()
        x, v, a = self._nominal(times)
        if self.tremor is not None:
            dx, dv, da = self.tremor(times)
            x, v, a = x + dx, v + dv, a + da
        if t_arr.ndim == 0:
            return x[0], v[0], a[0]
        return x, v, a

    def to_array(self, t: float | np.ndarray) -> np.ndarray:
        """``[x, v, a]`` side by side: shape ``(len(t), 9)`` (``(1, 9)`` for a float).

        Args:
            t: The time(s) [s].
        """
        return np.hstack(self(np.atleast_1d(np.asarray(t, dtype=float))))

    def depth(self, trocar: ArrayLike, t: float | np.ndarray) -> np.ndarray:
        """The insertion depth ``|x(t) - trocar|`` [m] at time(s) ``t``, the tremor included.

        Args:
            trocar: The trocar point [m].
            t: The time(s) [s].
        """
        x = self(t)[0]
        return cast("FloatArray", np.linalg.norm(x - _point("trocar", trocar), axis=-1))

    def _nominal(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self.segments:
            zeros = np.zeros((t.size, 3))
            return cast("FloatArray", self.start) + zeros, zeros, zeros.copy()
        x, v, a = (np.empty((t.size, 3)) for _ in range(3))
        which = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            mask = which == i
            if mask.any():
                x[mask], v[mask], a[mask] = seg.evaluate(t[mask])
        return x, v, a

    # -- checking ---------------------------------------------------------------------------------------------

    def check(self, trocar: ArrayLike, depth_range: tuple[float, float] = DEPTH_RANGE, *, wall_normal: ArrayLike,
              wall_margin: float = 0.0, step: float = CHECK_STEP) -> PathCheck:
        """Refuse, before anything runs, a path that leaves the insertion-depth range or the body.

        Accepted when, for all t in [t0, end], ``d_min + m <= |x(t) - trocar| <= d_max - m`` and
        ``(x(t) - trocar) . n >= wall_margin + m``, ``n`` the unit ``wall_normal`` (pointing into the body), ``m``
        the tremor's worst-case displacement ``|bound|`` (0 without tremor): the tremor-free path is checked with
        limits tightened by what the tremor can add. The path is evaluated on a grid of ``step`` (1 ms) from
        ``t0`` to the end, at every segment's ends, and at each segment's analytic extremes of depth and wall
        distance (a line's closest point to the trocar; an arc's stationary angles of ``A + B cos + C sin``), so
        the extremes are exact and the grid is a second net. The first crossing is then found by bisection.

        Args:
            trocar: The trocar point, the remote centre of motion [m].
            depth_range: ``(d_min, d_max)`` [m], 0 <= d_min < d_max.
            wall_normal: The entry direction, into the body.
            wall_margin: How far inside the wall the tip must stay [m], >= 0.
            step: Grid step [s], > 0.

        Returns:
            The extremes found (:class:`PathCheck`).

        Raises:
            PlanError: naming the first time [s] the path leaves its limits, the segment, the worst value and the
                limit (also as attributes), and the fix.
        """
        trocar = _point("trocar", trocar)
        normal = _unit("wall_normal", wall_normal)
        d_min, d_max = _depth_range(depth_range)
        if not (isinstance(wall_margin, int | float) and math.isfinite(wall_margin) and wall_margin >= 0):
            raise PlanError(f"wall_margin must be a distance >= 0 m, got {wall_margin!r}")
        if not (isinstance(step, int | float) and math.isfinite(step) and step > 0):
            raise PlanError(f"step must be a positive time in s (e.g. {CHECK_STEP}), got {step!r}")
        limits.check_steps(self.duration / step, 3)
        margin = float(np.linalg.norm(self.tremor.bound())) if self.tremor is not None else 0.0
        t = np.unique(np.concatenate([
            self.t0 + np.arange(int(math.floor(self.duration / step)) + 1) * step, self.times,
            *(seg._critical_times(trocar, normal) for seg in self.segments)]))
        t = t[(t >= self.t0) & (t <= self.end_time)]
        depth, wall = self._depth_and_wall(t, trocar, normal)
        # each limit as (what, values, limit, sign): violated where sign * (values - limit) < 0
        tests = [("depth_min", depth, d_min + margin, 1.0), ("depth_max", depth, d_max - margin, -1.0),
                 ("wall", wall, wall_margin + margin, 1.0)]
        first = None
        for what, values, limit, sign in tests:
            bad = np.flatnonzero(sign * (values - limit) < -_ROUNDING)
            if bad.size and (first is None or bad[0] < first[0]):
                first = (bad[0], what, values, limit, sign)
        if first is not None:
            self._refuse(t, *first, trocar=trocar, normal=normal, margin=margin)
        lo, hi, near = int(np.argmin(depth)), int(np.argmax(depth)), int(np.argmin(wall))
        return PathCheck(depth_min=float(depth[lo]), depth_min_time=float(t[lo]), depth_max=float(depth[hi]),
                         depth_max_time=float(t[hi]), wall_clearance=float(wall[near]),
                         wall_clearance_time=float(t[near]), margin=margin, samples=int(t.size))

    def _depth_and_wall(self, t: np.ndarray, trocar: np.ndarray,
                        normal: np.ndarray) -> tuple[FloatArray, FloatArray]:
        """The tremor-free path's depth ``|x - trocar|`` and wall distance ``(x - trocar) . normal`` [m] at ``t``."""
        rel = self._nominal(np.atleast_1d(t))[0] - trocar
        return cast("FloatArray", np.linalg.norm(rel, axis=1)), rel @ normal

    def _refuse(self, t: np.ndarray, i: int, what: str, values: np.ndarray, limit: float, sign: float, *,
                trocar: np.ndarray, normal: np.ndarray, margin: float) -> None:
        """Raise the :class:`PlanError` of the first crossing of a limit, at sample ``i`` of ``t``."""
        if i == 0:
            t_cross = float(t[0])
        else:  # bisect between the last sample inside and the first outside
            lo, hi = float(t[i - 1]), float(t[i])
            pick = 1 if what == "wall" else 0
            for _ in range(_BISECTIONS):
                mid = 0.5 * (lo + hi)
                value = self._depth_and_wall(np.array([mid]), trocar, normal)[pick][0]
                lo, hi = (mid, hi) if sign * (value - limit) >= -_ROUNDING else (lo, mid)
            t_cross = hi
        back = np.flatnonzero(sign * (values[i:] - limit) >= -_ROUNDING)
        stop = i + (back[0] if back.size else values.size - i)
        worst = i + int(np.argmin(sign * values[i:stop]))
        seg = self.segment_at(t_cross)
        if seg is None:  # a path without segments rests at its start
            where, moved = f"t = {t_cross:.4f} s, at the start of a path without segments", "the start"
        else:
            where = f"t = {t_cross:.4f} s, in segment {seg.name!r} ({seg.t0:.3f}-{seg.t1:.3f} s)"
            moved = f"the via point(s) of {seg.name!r}"
        tremor = f" (the limit tightened by the tremor's worst case, {margin:.3g} m)" if margin else ""
        value = float(values[worst])
        reach = f"reaches {value:.6f} m at t = {t[worst]:.4f} s"
        if what == "depth_max":
            message = (f"the insertion depth |x - trocar| exceeds d_max = {limit:.6f} m{tremor} from {where}: "
                       f"it {reach}; move {moved} closer to the trocar, or widen depth_range")
        elif what == "depth_min":
            message = (f"the insertion depth |x - trocar| falls below d_min = {limit:.6f} m{tremor} from {where}: "
                       f"it {reach}; move {moved} deeper, away from the trocar, or widen depth_range")
        else:
            message = (f"the tip crosses the abdominal wall (the plane through the trocar, normal "
                       f"{np.round(normal, 6).tolist()} into the body) from {where}: its distance inside the wall "
                       f"{reach}, below the limit {limit:.6f} m{tremor}; move {moved} into the body, along the entry "
                       "direction, or check that wall_normal points into the body")
        raise PlanError(message, time=t_cross, segment=None if seg is None else seg.name, value=value, limit=limit)


def _depth_range(depth_range: tuple[float, float]) -> tuple[float, float]:
    try:
        d_min, d_max = (float(d) for d in depth_range)
    except (TypeError, ValueError):
        raise PlanError(f"depth_range must be (d_min, d_max) in m, got {depth_range!r}") from None
    if not (math.isfinite(d_min) and 0 <= d_min < d_max):  # d_max may be inf: no upper limit
        raise PlanError(f"depth_range must be (d_min, d_max) with 0 <= d_min < d_max [m], got {depth_range!r}")
    return d_min, d_max


def _check_tremor(signal: TremorSignal) -> None:
    if getattr(signal, "n", None) != 3 or not callable(getattr(signal, "bound", None)):
        raise PlanError(f"the tremor must be a TremorSignal with n = 3, one per axis in m (e.g. tip_tremor()), got "
                        f"{signal!r:.80}")
    bound = np.asarray(signal.bound(), dtype=float)
    if np.any(bound > TREMOR_BOUND_LIMIT):
        raise PlanError(f"the tremor reaches {bound.max():.3g} m per axis, over {TREMOR_BOUND_LIMIT} m: give its "
                        f"amplitude in metres (physiological tremor is 50-200 um RMS at the tool, Wells et al. 2013; "
                        f"e.g. amplitude={TIP_TREMOR_AMPLITUDE})")


def tip_tremor(amplitude: float | ArrayLike = TIP_TREMOR_AMPLITUDE, *, seed: int = 0, **options: Any) -> TremorSignal:
    """Physiological hand tremor at the instrument tip, one component per world axis [m].

    A :class:`~lapgrasp.tremor.TremorSignal` with ``n = 3``: 8-12 Hz, drifting, amplitude-modulated. The default
    ``A0`` = 0.15 mm per axis gives a 3-D RMS of about 0.19 mm, in the 144-285 um Wells et al. (IEEE SMC 2013)
    measured at the tool (after motion scaling, for a teleoperated tip).

    Args:
        amplitude: ``A0`` [m], one value or one per axis.
        seed: Seed of the frequencies and phases.
        **options: Further :class:`~lapgrasp.tremor.TremorSignal` arguments (``band``, ``modulation``, ...).
    """
    return TremorSignal(amplitude=amplitude, n=3, seed=seed, **options)


def suturing_path(trocar: ArrayLike, entry_direction: ArrayLike, *, start: ArrayLike | None = None,
                  site: ArrayLike | None = None, hover: float = 0.01, radius: float = 0.01,
                  tilt: float = math.radians(30.0), stitch_angle: float = 2 * math.pi, grasp: ArrayLike | None = None,
                  retract: float = 0.02, dwell: float = 0.5, grasp_dwell: float = 0.5, v_max: float = V_MAX,
                  a_max: float | None = None, min_duration: float = 0.5,
                  depth_range: tuple[float, float] | None = DEPTH_RANGE, t0: float = 0.0) -> TaskPath:
    """The standard laparoscopic suturing task for the tip, through the trocar, checked before it is returned.

    With ``u`` the unit entry direction and ``l`` a unit vector normal to it (the world axis least aligned with
    ``u``, made orthogonal: x for a vertical entry), the segments are:

    1. ``"approach"``: a line from ``start`` to ``hover`` above the suture site, back along the shaft's axis
       ``a = (site - trocar) / |site - trocar|``: to ``site - hover a``;
    2. ``"aim"``: a dwell of ``dwell``;
    3. ``"descend"``: a line to the stitch circle's start, ``site + radius b`` (``b`` normal to ``a``, the same
       rule as ``l``);
    4. ``"stitch"``: an arc of ``stitch_angle`` (a full circle) of ``radius`` about the site, in the plane whose
       normal is ``a`` tilted by ``tilt`` about ``b``: the plane normal to the instrument axis, tilted;
    5. ``"to grasp"``: a line to ``grasp`` (default ``site - radius b``, across the circle, where the needle
       comes out), then ``"grasp"``: a dwell of ``grasp_dwell`` while the jaws close;
    6. ``"retract"``: a line ``retract`` back along the shaft towards the trocar.

    Every move is timed by :func:`min_jerk_duration` (``T = max(min_duration, 15/8 L / v_max, ...)``). With the
    defaults the tip stays 0.158-0.183 m from the trocar, inside :data:`DEPTH_RANGE`.

    Args:
        trocar: The trocar point [m], the remote centre of motion.
        entry_direction: ``u``, into the body (any length).
        start: The tip at ``t0`` [m]; default ``trocar + 0.16 u``, on the entry axis.
        site: The suture site [m], the centre of the stitch circle; default ``trocar + 0.175 u + 0.03 l``.
        hover: How far above the site the approach ends [m], >= 0.
        radius: Of the stitch circle [m], > 0 (10 mm: a needle of that size).
        tilt: [rad], in (-90, 90) deg.
        stitch_angle: [rad], non-zero.
        grasp: Where the tip grasps after the stitch [m].
        retract: How far the tip withdraws along the shaft at the end [m], >= 0 (0: no retract).
        dwell: The aim before the descent [s], >= 0 (0: no dwell).
        grasp_dwell: The grasp [s], >= 0 (0: no dwell).
        v_max: Tip speed limit [m/s] (:data:`V_MAX`).
        a_max: Tip acceleration limit [m/s^2] or ``None``.

        min_duration: The shortest move [s].
        depth_range: ``(d_min, d_max)`` [m] to check against, with the wall; ``None`` checks the wall only.
        t0: Start time [s].

    Raises:
        PlanError: bad arguments, or a path that leaves ``depth_range`` or the body (from :meth:`TaskPath.check`).
    """
    trocar = _point("trocar", trocar)
    u = _unit("entry_direction", entry_direction)
    lateral = _perpendicular(u)
    start = trocar + 0.16 * u if start is None else _point("start", start)
    site = trocar + 0.175 * u + 0.03 * lateral if site is None else _point("site", site)
    for name, value, low in (("hover", hover, 0.0), ("retract", retract, 0.0), ("dwell", dwell, 0.0),
                             ("grasp_dwell", grasp_dwell, 0.0)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= low):
            raise PlanError(f"{name} must be a number >= {low}, got {value!r}")
    if not (isinstance(radius, int | float) and math.isfinite(radius) and radius > 0):
        raise PlanError(f"radius must be a positive length in m (e.g. 0.01), got {radius!r}")
    if not (isinstance(tilt, int | float) and abs(tilt) < math.pi / 2):
        raise PlanError(f"tilt must be an angle in rad within (-pi/2, pi/2), got {tilt!r}; use math.radians(...)")
    to_site = site - trocar
    if np.linalg.norm(to_site) < 1e-9:
        raise PlanError("the suture site is the trocar point; put it inside the body")
    axis = to_site / np.linalg.norm(to_site)
    b = _perpendicular(axis)
    normal = math.cos(tilt) * axis + math.sin(tilt) * np.cross(b, axis)  # the axis rotated by tilt about b
    path = TaskPath.start_at(start, v_max=v_max, a_max=a_max, min_duration=min_duration, t0=t0)
    path = path.line_to(site - hover * axis, name="approach")
    if dwell > 0:
        path = path.dwell(dwell, name="aim")
    path = path.line_to(site + radius * b, name="descend").arc(site, normal, stitch_angle, name="stitch")
    grasp = site - radius * b if grasp is None else _point("grasp", grasp)
    if np.linalg.norm(grasp - path.end) > 0:
        path = path.line_to(grasp, name="to grasp")
    if grasp_dwell > 0:
        path = path.dwell(grasp_dwell, name="grasp")
    if retract > 0:
        back = path.end - trocar
        path = path.line_to(path.end - retract * back / np.linalg.norm(back), name="retract")
    path.check(trocar, depth_range if depth_range is not None else (0.0, math.inf), wall_normal=u)
    return path


#: The keys of a scenario's ``[task]`` (:func:`task_path`).
TASK_KEYS = frozenset({"type", "entry", "depth", "v_max", "a_max", "radius", "tilt", "site", "start", "hover",
                       "retract", "dwell", "tremor"})


def task_path(ts: Mapping[str, Any], trocar: FloatArray | None) -> TaskPath:
    """A scenario's ``[task]``: the tip's path (:func:`suturing_path`), with its hand tremor if asked.

    Args:
        ts: The ``[task]`` table (:data:`TASK_KEYS`).
        trocar: The trocar point [m] (``[rcm] point``), which a suture enters through.

    Raises:
        ScenarioError: a bad key or value; PlanError: a path its checks refuse.
    """
    schema.check_keys("task", ts, TASK_KEYS, {"type", "entry"})
    schema.choice("task type", ts["type"], ("suture",))
    if trocar is None:
        raise ScenarioError("[task] type 'suture' needs [rcm] point, the trocar it enters through")
    kwargs: dict[str, Any] = {}
    for key in ("site", "start"):
        if key in ts:
            kwargs[key] = schema.vector(f"task.{key}", ts[key], 3)
    for key in ("v_max", "a_max", "radius", "hover", "retract", "dwell"):
        if key in ts:
            kwargs[key] = schema.number(f"task.{key}", ts[key], positive=key in ("v_max", "a_max", "radius"))
    if "tilt" in ts:
        kwargs["tilt"] = np.radians(schema.number("task.tilt", ts["tilt"]))
    depth = schema.vector("task.depth", ts["depth"], 2) if "depth" in ts else np.array(DEPTH_RANGE)
    entry = schema.vector("task.entry", ts["entry"], 3)
    path = suturing_path(trocar, entry, depth_range=(depth[0], depth[1]), **kwargs)
    if "tremor" in ts:
        signal = TremorSignal.from_table(schema.subtable("task.tremor", ts["tremor"]), 3, "task.tremor")
        path = path.with_tremor(signal)
        path.check(trocar, (depth[0], depth[1]), wall_normal=entry)
    return path
