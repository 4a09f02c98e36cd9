"""Task-space paths through a trocar: analytic derivatives, continuity, limits, the depth and wall check."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from lapgrasp.exceptions import LimitExceeded, NameNotFound, PlanError
from lapgrasp.plan import (
    DEPTH_RANGE,
    PEAK_ACCELERATION_FACTOR,
    PEAK_SPEED_FACTOR,
    V_MAX,
    Arc,
    Dwell,
    Line,
    TaskPath,
    min_jerk_duration,
    suturing_path,
    tip_tremor,
)
from lapgrasp.tremor import TremorSignal

TROCAR = np.array([0.02, -0.01, 0.30])  # [m]
ENTRY = np.array([0.1, 0.2, -1.0]) / np.linalg.norm([0.1, 0.2, -1.0])  # into the body, not along an axis


def _profile_root(s: float) -> float:
    """tau in [0, 1] with 10 tau^3 - 15 tau^4 + 6 tau^5 = s, from numpy's polynomial roots (independent of
    the bisection in plan.py)."""
    roots = np.roots([6.0, -15.0, 10.0, 0.0, 0.0, -s])
    real = roots[(np.abs(roots.imag) < 1e-9) & (roots.real >= -1e-12) & (roots.real <= 1 + 1e-12)].real
    assert real.size == 1
    return float(real[0])


def _hand_built() -> TaskPath:
    """Every segment kind, a negative arc angle, and an acceleration limit that is active on the small circle."""
    p0 = TROCAR + 0.16 * ENTRY
    side = np.cross(ENTRY, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    centre = TROCAR + 0.17 * ENTRY
    return (TaskPath.start_at(p0, v_max=0.025, a_max=0.05, t0=0.3)
            .line_to(centre + 0.004 * side, name="in")
            .dwell(0.4, name="hold")
            .arc(centre, ENTRY + 0.3 * np.cross(ENTRY, side), angle=-1.5 * np.pi, name="small circle")
            .through([centre + [0.01, 0.0, 0.0], p0], names=["out", "home"]))


PATHS = {
    "suturing": suturing_path(TROCAR, ENTRY),
    "suturing+tremor": suturing_path(TROCAR, ENTRY).with_tremor(tip_tremor(seed=3)),
    "hand-built": _hand_built(),
}


def _away_from_boundaries(path: TaskPath, t: np.ndarray, gap: float = 1e-4) -> np.ndarray:
    # the jerk jumps at a boundary, so a central difference of v straddling one is O(h) off: stay 10 h away
    return t[np.min(np.abs(t[:, None] - path.times[None, :]), axis=1) > gap]


@pytest.mark.parametrize("name", PATHS)
def test_velocity_and_acceleration_equal_central_differences_of_position(name):
    path = PATHS[name]
    h = 1e-5  # [s]
    t = _away_from_boundaries(path, np.linspace(path.t0 - 0.2, path.end_time + 0.2, 4001))
    x, v, a = path(t)
    xp, vp, _ = path(t + h)
    xm, vm, _ = path(t - h)
    v_peak = np.linalg.norm(v, axis=1).max()
    a_peak = np.linalg.norm(a, axis=1).max()
    # truncation h^2/6 * jerk ~ 1e-11 m/s, rounding eps |x| / h ~ 1e-11 m/s: far inside 1e-6 of the peak
    np.testing.assert_allclose((xp - xm) / (2 * h), v, rtol=0, atol=1e-6 * v_peak)
    np.testing.assert_allclose((vp - vm) / (2 * h), a, rtol=0, atol=1e-6 * a_peak)


@pytest.mark.parametrize("name", ["suturing", "hand-built"])
def test_position_velocity_and_acceleration_are_continuous_at_every_boundary(name):
    path = PATHS[name]
    for left, right in zip(path.segments, path.segments[1:], strict=False):
        assert left.t1 == right.t0  # the times chain exactly
        xl, vl, al = left.evaluate(np.array([left.t1]))
        xr, vr, ar = right.evaluate(np.array([right.t0]))
        np.testing.assert_allclose(xl, xr, rtol=0, atol=1e-12)  # [m]
        np.testing.assert_allclose(vl, vr, rtol=0, atol=1e-9)  # [m/s]: rest-to-rest, both zero
        np.testing.assert_allclose(al, ar, rtol=0, atol=1e-9)  # [m/s^2]
        np.testing.assert_allclose(vl, 0.0, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ar, 0.0, rtol=0, atol=1e-9)
    for b in path.times:  # and through the path's own dispatch: the float before the boundary and the boundary
        before, at = path(np.nextafter(b, -np.inf)), path(b)
        np.testing.assert_allclose(before[0], at[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(before[1], at[1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(before[2], at[2], rtol=0, atol=1e-9)


def test_the_stitch_is_a_10_mm_circle_in_the_plane_tilted_30_degrees_from_the_instrument_axis():
    path = PATHS["suturing"]
    stitch = path.segment("stitch")
    site = TROCAR + 0.175 * ENTRY + 0.03 * _lateral(ENTRY)  # the default site
    np.testing.assert_allclose(stitch.centre, site, rtol=0, atol=1e-15)
    t = np.linspace(stitch.t0, stitch.t1, 2001)
    x, v, a = path(t)
    rel = x - stitch.centre
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), 0.010, rtol=0, atol=1e-12)  # radius 10 mm
    np.testing.assert_allclose(rel @ stitch.normal, 0.0, rtol=0, atol=1e-12)  # in its plane
    # the plane found independently (SVD of the points) is tilted 30 deg from the instrument axis at the site
    fitted = np.linalg.svd(rel - rel.mean(axis=0))[2][-1]
    axis = (site - TROCAR) / np.linalg.norm(site - TROCAR)
    assert abs(math.degrees(math.acos(abs(fitted @ axis))) - 30.0) < 1e-9  # [deg]
    assert abs(math.degrees(math.acos(stitch.normal @ axis)) - 30.0) < 1e-12
    np.testing.assert_allclose(x[-1], x[0], rtol=0, atol=1e-12)  # a full circle closes
    # kinematics of a circle: v tangent, the radial part of a is the centripetal -|v|^2 / r
    speed2 = np.einsum("ij,ij->i", v, v)
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, rel), 0.0, rtol=0, atol=1e-15)
    radial = np.einsum("ij,ij->i", a, rel) / 0.010
    np.testing.assert_allclose(radial, -speed2 / 0.010, rtol=0, atol=1e-9 * stitch.peak_acceleration)


def _lateral(u):
    axis = np.eye(3)[int(np.argmin(np.abs(u)))]
    w = axis - (axis @ u) * u
    return w / np.linalg.norm(w)


@pytest.mark.parametrize("name", ["suturing", "hand-built"])
def test_sampled_peaks_respect_the_limits_and_the_analytic_peaks_match_them(name):
    path = PATHS[name]
    t = np.arange(path.t0, path.end_time, 1e-4)
    _, v, a = path(t)
    speed, acc = np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1)
    assert speed.max() <= path.v_max * (1 + 1e-12)
    assert speed.max() <= path.peak_speed * (1 + 1e-12)
    assert speed.max() >= path.peak_speed * (1 - 1e-6)  # a 0.1 ms grid misses the peak by O(dt^2)
    assert acc.max() <= path.peak_acceleration * (1 + 1e-9)
    assert acc.max() >= path.peak_acceleration * (1 - 1e-4)  # the peak sits at an irrational tau: a grid sample
    if path.a_max is not None:
        assert acc.max() <= path.a_max * (1 + 1e-9)


def test_the_speed_limit_is_active_on_a_long_straight_move():
    length, v_max = 0.08, 0.02  # [m], [m/s]
    p0 = TROCAR + 0.15 * ENTRY
    path = TaskPath.start_at(p0, v_max=v_max).line_to(p0 + length * _lateral(ENTRY), name="long")
    seg = path.segment("long")
    assert abs(seg.duration - PEAK_SPEED_FACTOR * length / v_max) < 1e-15 * seg.duration  # T = 15/8 L / v_max
    _, v, _ = path(np.linspace(seg.t0, seg.t1, 20001))
    speed = np.linalg.norm(v, axis=1)
    assert abs(speed.max() / v_max - 1) < 1e-3  # the limit is reached
    assert speed.max() <= v_max * (1 + 1e-12)  # and kept
    assert abs(path(seg.t0 + seg.duration / 2)[1] @ _lateral(ENTRY) - v_max) < 1e-15  # at mid time exactly


def test_duration_is_the_largest_of_the_floor_the_speed_bound_and_the_acceleration_bound():
    L = 0.05  # [m]
    assert min_jerk_duration(L, 0.02) == pytest.approx(15 / 8 * L / 0.02, rel=1e-15)
    assert min_jerk_duration(L, 0.02, min_duration=10.0) == 10.0
    assert min_jerk_duration(L, 0.02, a_max=1e-3) == pytest.approx(math.sqrt(10 / math.sqrt(3) * L / 1e-3), rel=1e-15)
    assert PEAK_ACCELERATION_FACTOR == pytest.approx(5.7735, abs=1e-4)
    assert min_jerk_duration(0.0, 0.02, min_duration=0.5) == 0.5
    # on an arc the acceleration bound includes v^2 / r: an independent dense maximum of |a| T^2 / L
    tau = np.linspace(0, 1, 200001)
    ds, dds = 30 * tau**2 * (1 - tau) ** 2, 60 * tau * (1 - tau) * (1 - 2 * tau)
    turn = 2 * math.pi
    factor = np.hypot(dds, turn * ds**2).max()
    T = min_jerk_duration(turn * 0.01, 1.0, a_max=0.1, radius=0.01)
    assert T == pytest.approx(math.sqrt(factor * turn * 0.01 / 0.1), rel=1e-9)


def test_an_acceleration_limit_is_active_on_a_short_move_and_on_a_small_circle():
    a_max = 0.05  # [m/s^2]
    p0 = TROCAR + 0.16 * ENTRY
    side = _lateral(ENTRY)
    path = (TaskPath.start_at(p0, v_max=0.05, a_max=a_max).line_to(p0 + 0.003 * side, name="short")
            .arc(p0, ENTRY, name="circle"))
    for name in ("short", "circle"):
        seg = path.segment(name)
        _, _, a = path(np.linspace(seg.t0, seg.t1, 100001))
        acc = np.linalg.norm(a, axis=1)
        assert acc.max() <= a_max * (1 + 1e-9)
        assert acc.max() >= a_max * (1 - 1e-3)  # the limit is reached
        assert seg.peak_speed < 0.05  # the speed limit is not the one in force


def test_the_default_suturing_path_is_inside_the_body_and_within_its_depth_range():
    path = PATHS["suturing"]
    assert [s.name for s in path.segments] == ["approach", "aim", "descend", "stitch", "to grasp", "grasp", "retract"]
    assert [s.kind for s in path.segments] == ["line", "dwell", "line", "arc", "line", "dwell", "line"]
    assert path.duration == pytest.approx(sum(s.duration for s in path.segments), rel=1e-15)
    assert path.peak_speed == pytest.approx(V_MAX, rel=1e-12)  # every move is speed-limited
    report = path.check(TROCAR, DEPTH_RANGE, wall_normal=ENTRY)
    t = np.arange(path.t0, path.end_time, 1e-4)
    depth = path.depth(TROCAR, t)
    inside = (path(t)[0] - TROCAR) @ ENTRY
    assert DEPTH_RANGE[0] <= depth.min() and depth.max() <= DEPTH_RANGE[1]
    assert inside.min() > 0.1  # [m] well inside the wall
    # the check's analytic extremes are at least as extreme as a 0.1 ms grid, and agree with it closely
    assert report.depth_min <= depth.min() + 1e-15 and report.depth_max >= depth.max() - 1e-15
    assert report.depth_max - depth.max() < 1e-9 and depth.min() - report.depth_min < 1e-9
    assert report.wall_clearance <= inside.min() + 1e-15
    assert report.margin == 0.0
    np.testing.assert_allclose(path(path.t0)[0], TROCAR + 0.16 * ENTRY, rtol=0, atol=1e-15)  # the default start
    retract = path.segment("retract")  # back along the shaft, towards the trocar
    back = retract.end - retract.start
    assert np.linalg.norm(back) == pytest.approx(0.02, rel=1e-12)
    assert np.linalg.norm(np.cross(back, retract.start - TROCAR)) < 1e-15
    assert np.linalg.norm(retract.end - TROCAR) < np.linalg.norm(retract.start - TROCAR)


def test_a_path_going_too_deep_is_refused_at_the_first_time_it_leaves_the_range():
    p0, p1 = TROCAR + 0.17 * ENTRY, TROCAR + 0.25 * ENTRY
    path = TaskPath.start_at(p0, t0=1.0).dwell(0.5, name="wait").line_to(p1, name="deep")
    seg = path.segment("deep")
    t_star = seg.t0 + seg.duration * _profile_root((0.20 - 0.17) / 0.08)  # depth 0.20 m on the way
    with pytest.raises(PlanError, match=r"exceeds d_max = 0\.200000 m") as info:
        path.check(TROCAR, (0.15, 0.20), wall_normal=ENTRY)
    err = info.value
    assert abs(err.time - t_star) < 1e-9  # [s]
    assert err.segment == "deep" and err.limit == 0.20
    assert err.value == pytest.approx(0.25, abs=1e-12)  # the worst depth, at the segment's end
    message = str(err)
    assert f"t = {t_star:.4f} s" in message and "'deep'" in message
    assert "closer to the trocar, or widen depth_range" in message
    assert isinstance(err, ValueError)


def test_a_path_coming_too_close_to_the_trocar_is_refused():
    p0, p1 = TROCAR + 0.17 * ENTRY, TROCAR + 0.10 * ENTRY
    path = TaskPath.start_at(p0).line_to(p1, name="shallow")
    t_star = path.segment("shallow").duration * _profile_root((0.17 - 0.15) / 0.07)
    with pytest.raises(PlanError, match=r"falls below d_min = 0\.150000 m") as info:
        path.check(TROCAR, (0.15, 0.20), wall_normal=ENTRY)
    assert abs(info.value.time - t_star) < 1e-9
    assert f"t = {t_star:.4f} s" in str(info.value) and "deeper, away from the trocar" in str(info.value)


def test_a_path_crossing_the_abdominal_wall_is_refused():
    p0, p1 = TROCAR + 0.05 * ENTRY + 0.1 * _lateral(ENTRY), TROCAR - 0.02 * ENTRY + 0.1 * _lateral(ENTRY)
    path = TaskPath.start_at(p0).line_to(p1, name="out")
    t_star = path.segment("out").duration * _profile_root(0.05 / 0.07)  # wall distance 0 on the way
    with pytest.raises(PlanError, match="crosses the abdominal wall") as info:
        path.check(TROCAR, (0.0, np.inf), wall_normal=ENTRY)
    err = info.value
    assert abs(err.time - t_star) < 1e-9
    assert err.value == pytest.approx(-0.02, abs=1e-12) and err.limit == 0.0
    assert f"t = {t_star:.4f} s" in str(err) and "check that wall_normal points into the body" in str(err)
    with pytest.raises(PlanError, match="crosses the abdominal wall"):  # the wrong sign is caught at once
        PATHS["suturing"].check(TROCAR, DEPTH_RANGE, wall_normal=-ENTRY)


def test_an_excursion_between_grid_points_is_found_by_the_analytic_extremes():
    side = _lateral(ENTRY)
    a, b = TROCAR + 0.15 * ENTRY - 0.09 * side, TROCAR + 0.15 * ENTRY + 0.09 * side
    a, b = TROCAR + 0.17 * (a - TROCAR) / np.linalg.norm(a - TROCAR), TROCAR + 0.17 * (b - TROCAR) / np.linalg.norm(
        b - TROCAR)  # both ends at depth 0.17 m; the chord dips to sqrt(0.17^2 - 0.09^2) ~ 0.144 m
    path = TaskPath.start_at(a).line_to(b, name="chord")
    closest = math.sqrt(0.17**2 - (np.linalg.norm(b - a) / 2) ** 2)
    with pytest.raises(PlanError, match="falls below d_min") as info:
        path.check(TROCAR, (0.15, 0.20), wall_normal=ENTRY, step=100.0)  # a grid of the two ends only
    assert info.value.value == pytest.approx(closest, abs=1e-12)
    half = np.linalg.norm(b - a) / 2
    s_cross = (half - math.sqrt(0.15**2 - closest**2)) / (2 * half)  # depth 0.15 m on the way in
    assert abs(info.value.time - path.segment("chord").duration * _profile_root(s_cross)) < 1e-9
    # on an arc: the deepest point of a circle is sqrt(A + sqrt(B^2 + C^2)), between grid points
    centre, radius, normal = TROCAR + 0.18 * ENTRY, 0.03, ENTRY + 2.0 * side
    normal /= np.linalg.norm(normal)
    e1 = np.cross(normal, side)
    e1 /= np.linalg.norm(e1)
    circle = TaskPath.start_at(centre + radius * e1).arc(centre, normal, name="wide")
    w = centre - TROCAR
    deepest = math.sqrt(w @ w + radius**2 + 2 * radius * np.hypot(w @ e1, w @ np.cross(normal, e1)))
    with pytest.raises(PlanError, match="exceeds d_max") as info:
        circle.check(TROCAR, (0.10, 0.19), wall_normal=ENTRY, step=100.0)
    assert info.value.value == pytest.approx(deepest, abs=1e-12)
    report = circle.check(TROCAR, (0.10, 0.25), wall_normal=ENTRY, step=100.0)
    assert report.depth_max == pytest.approx(deepest, abs=1e-12)


def test_the_check_tightens_the_limits_by_the_tremor_bound():
    p0 = TROCAR + 0.17 * ENTRY
    path = TaskPath.start_at(p0).line_to(TROCAR + 0.1999 * ENTRY, name="near the limit")
    path.check(TROCAR, (0.15, 0.20), wall_normal=ENTRY)  # 0.1 mm inside: accepted
    tremor = tip_tremor()
    margin = np.linalg.norm(tremor.bound())
    assert margin > 1e-4  # [m] so the tremor can reach past the limit
    with pytest.raises(PlanError, match=r"tightened by the tremor's worst case") as info:
        path.with_tremor(tremor).check(TROCAR, (0.15, 0.20), wall_normal=ENTRY)
    assert info.value.limit == pytest.approx(0.20 - margin, abs=1e-15)
    report = path.with_tremor(tremor).check(TROCAR, (0.15, 0.21), wall_normal=ENTRY)
    assert report.margin == margin


def test_tremor_is_added_to_x_v_and_a_and_has_the_physiological_size():
    path = PATHS["suturing"]
    signal = tip_tremor(seed=3)
    t = np.linspace(-1.0, path.end_time + 1.0, 3001)
    for with_, without, tremor in zip(path.with_tremor(signal)(t), path(t), signal(t), strict=True):
        np.testing.assert_allclose(with_ - without, tremor, rtol=0, atol=1e-15)
    assert path.with_tremor(signal).nominal.tremor is None
    assert path.with_tremor(signal).with_tremor(None).tremor is None
    x = tip_tremor(seed=0)(np.arange(0.0, 60.0, 1e-3))[0]
    rms = math.sqrt(np.mean(np.sum(x**2, axis=1)))
    assert 144e-6 <= rms <= 285e-6  # [m] 3-D RMS at the tool, Wells et al. 2013


def test_shapes_and_holding_before_and_after():
    path = PATHS["hand-built"]
    x, v, a = path(1.0)
    assert x.shape == v.shape == a.shape == (3,)
    t = np.linspace(0, path.end_time, 7)
    x, v, a = path(t)
    assert x.shape == (7, 3)
    table = path.to_array(t)
    assert table.shape == (7, 9)
    np.testing.assert_array_equal(table, np.hstack([x, v, a]))
    assert path.to_array(1.0).shape == (1, 9)
    for when, where in ((path.t0 - 5.0, path.start), (path.end_time + 5.0, path.end)):
        x, v, a = path(when)
        np.testing.assert_array_equal(x, where)
        np.testing.assert_array_equal(v, 0.0)
        np.testing.assert_array_equal(a, 0.0)
    assert path.times[0] == 0.3 and path.duration == pytest.approx(path.end_time - 0.3, rel=1e-15)
    assert path.segment_at(path.segment("hold").t0).name == "hold"  # the later segment at a boundary
    assert TaskPath.start_at(TROCAR).segment_at(0.0) is None
    empty = TaskPath.start_at(TROCAR + 0.17 * ENTRY)
    assert empty.duration == 0.0 and empty.peak_speed == 0.0 and empty.length == 0.0
    np.testing.assert_array_equal(empty(np.array([0.0, 1.0]))[0], np.tile(empty.start, (2, 1)))
    assert empty.check(TROCAR, wall_normal=ENTRY).samples == 1


def test_a_path_built_from_segments_directly_chains_and_keeps_the_limits():
    p0, p1 = TROCAR + 0.16 * ENTRY, TROCAR + 0.17 * ENTRY
    line = Line(name="move", t0=0.0, duration=1.0, start_point=p0, goal=p1)
    turn = Arc(name="turn", t0=1.5, duration=2.0, centre=line.end + 0.005 * _lateral(ENTRY), normal=ENTRY,
               start_point=line.end, angle=math.pi)
    path = TaskPath(start=p0, segments=[line, Dwell(name="hold", t0=1.0, duration=0.5, point=line.end), turn])
    assert path.duration == 3.5 and path.length == pytest.approx(0.01 + 0.005 * math.pi, rel=1e-12)
    np.testing.assert_allclose(path.end, line.end + 0.01 * _lateral(ENTRY), rtol=0, atol=1e-15)  # half a turn
    assert turn.radius == pytest.approx(0.005, rel=1e-12) and abs(turn.normal @ ENTRY - 1) < 1e-15
    assert line.peak_speed == pytest.approx(15 / 8 * 0.01, rel=1e-15)
    assert line.peak_acceleration == pytest.approx(10 / math.sqrt(3) * 0.01, rel=1e-15)


def test_a_plan_error_survives_pickling_with_its_attributes():
    err = PlanError("message", time=1.5, segment="approach", value=0.21, limit=0.2)
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.time, back.segment, back.value, back.limit) == ("message", 1.5, "approach", 0.21, 0.2)


_P0 = TROCAR + 0.16 * ENTRY
_LINE = Line(name="l", t0=0.0, duration=1.0, start_point=_P0, goal=_P0 + [0.01, 0, 0])
BAD = {
    "negative length": (lambda: min_jerk_duration(-1.0), "length must be"),
    "zero radius": (lambda: min_jerk_duration(1.0, radius=0.0), "radius must be > 0"),
    "zero v_max": (lambda: min_jerk_duration(1.0, v_max=0.0), "v_max must be a positive tip speed"),
    "negative a_max": (lambda: TaskPath.start_at(_P0, a_max=-1.0), "a_max must be a positive"),
    "negative floor": (lambda: TaskPath.start_at(_P0, min_duration=-1.0), "min_duration must be"),
    "2-D start": (lambda: TaskPath.start_at([0.0, 0.0]), "start must be a finite point"),
    "infinite t0": (lambda: TaskPath.start_at(_P0, t0=math.inf), "t0 must be a finite time"),
    "zero normal": (lambda: TaskPath.start_at(_P0).arc(_P0 + [0.01, 0, 0], [0, 0, 0]), "non-zero direction"),
    "unnamed": (lambda: Dwell(name="", t0=0.0, duration=1.0, point=_P0), "non-empty string"),
    "nan t0": (lambda: Dwell(name="d", t0=math.nan, duration=1.0, point=_P0), "t0 must be a finite time"),
    "zero duration": (lambda: TaskPath.start_at(_P0).dwell(0.0), "duration must be a positive"),
    "line to itself": (lambda: TaskPath.start_at(_P0).line_to(_P0), "use dwell"),
    "degenerate line": (lambda: Line(name="l", t0=0, duration=1, start_point=_P0, goal=_P0), "use dwell"),
    "arc at its centre": (lambda: TaskPath.start_at(_P0).arc(_P0, [0, 0, 1]), "start point is the centre"),
    "arc off its plane": (lambda: TaskPath.start_at(_P0).arc(_P0 + [0.01, 0, 0.01], [0, 0, 1]), "off the arc's plane"),
    "zero angle": (lambda: TaskPath.start_at(_P0).arc(_P0 + [0.01, 0, 0], [0, 0, 1], angle=0.0), "non-zero number"),
    "names for via points": (lambda: TaskPath.start_at(_P0).through([TROCAR + 0.17 * ENTRY], names=[]), "one name"),
    "negative via dwell": (lambda: TaskPath.start_at(_P0).through([TROCAR + 0.17 * ENTRY], dwell=-1), "dwell must"),
    "not a segment": (lambda: TaskPath(start=_P0, segments=["line"]), "segments must be Line, Arc or Dwell"),
    "gap in time": (lambda: TaskPath(start=_P0, t0=0.5, segments=[_LINE]), "not where the path before it ends"),
    "gap in space": (lambda: TaskPath(start=TROCAR, segments=[_LINE]), "start it at the previous end"),
    "too fast": (lambda: TaskPath(start=_P0, segments=[_LINE], v_max=0.01), r"give it at least 1\.875 s"),
    "too brisk": (lambda: TaskPath(start=_P0, segments=[_LINE], a_max=0.01), "over a_max"),
    "2-D tremor": (lambda: TaskPath.start_at(_P0).with_tremor(TremorSignal(1e-4, n=2)), "n = 3"),
    "tremor in mm": (lambda: TaskPath.start_at(_P0).with_tremor(tip_tremor(0.15)), "amplitude in metres"),
    "depth range": (lambda: PATHS["suturing"].check(TROCAR, (0.2, 0.1), wall_normal=ENTRY), "0 <= d_min < d_max"),
    "depth range shape": (lambda: PATHS["suturing"].check(TROCAR, 0.2, wall_normal=ENTRY), r"\(d_min, d_max\)"),
    "wall margin": (lambda: PATHS["suturing"].check(TROCAR, wall_normal=ENTRY, wall_margin=-1.0), "wall_margin"),
    "check step": (lambda: PATHS["suturing"].check(TROCAR, wall_normal=ENTRY, step=0.0), "step must be a positive"),
    "hover": (lambda: suturing_path(TROCAR, ENTRY, hover=-0.01), "hover must be a number >= 0"),
    "radius": (lambda: suturing_path(TROCAR, ENTRY, radius=0.0), "radius must be a positive length"),
    "tilt in degrees": (lambda: suturing_path(TROCAR, ENTRY, tilt=30.0), "use math.radians"),
    "site at the trocar": (lambda: suturing_path(TROCAR, ENTRY, site=TROCAR), "put it inside the body"),
    "zero entry": (lambda: suturing_path(TROCAR, [0, 0, 0]), "entry_direction must be a non-zero direction"),
    "site too deep": (lambda: suturing_path(TROCAR, ENTRY, site=TROCAR + 0.21 * ENTRY), "'descend'"),
}


@pytest.mark.parametrize("name", BAD)
def test_bad_requests_raise_plan_errors_that_name_the_problem(name):
    build, needle = BAD[name]
    with pytest.raises(PlanError, match=needle):
        build()


def test_an_unknown_segment_and_a_huge_check_grid_raise_the_package_errors():
    with pytest.raises(NameNotFound, match="unknown segment 'nope'; valid names: approach, aim"):
        PATHS["suturing"].segment("nope")
    with pytest.raises(LimitExceeded, match="simulation steps"):
        PATHS["suturing"].check(TROCAR, wall_normal=ENTRY, step=1e-9)
