"""References: analytic derivatives against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from lapgrasp.references import Constant, MinimumJerk, ReferenceSpecError, Sinusoid, ViaPoints, paper_reference

REFERENCES = {
    "paper": paper_reference(),
    "sinusoid": Sinusoid(amplitude=[0.3, 0.1, 0.2], omega=[1.0, 2.5, 7.0], phase=[0.1, 0.2, 0.3], offset=[0, 1, -1]),
    "min-jerk": MinimumJerk(start=[0.0, 1.0], goal=[1.0, -0.5], duration=2.0, t0=0.5),
    "via-points": ViaPoints(times=[0.0, 1.0, 2.5, 4.0], points=[[0, 0], [1, -1], [0.5, 0.3], [0, 0]]),
    "constant": Constant([0.2, -0.4]),
}


@pytest.mark.parametrize("name", REFERENCES)
def test_velocity_and_acceleration_equal_finite_differences(name):
    ref = REFERENCES[name]
    h = 1e-5  # [s]
    t = np.linspace(0.05, 3.9, 97)
    q, v, a = ref(t)
    qp, vp, _ = ref(t + h)
    qm, vm, _ = ref(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), v, atol=1e-8)  # O(h^2) truncation, eps/h rounding
    np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-6)


def test_paper_reference_is_half_sin_cos():
    t = np.linspace(0, 10, 11)
    q, v, a = paper_reference()(t)
    np.testing.assert_allclose(q, 0.5 * np.stack([np.sin(t), np.cos(t)], axis=1), atol=1e-15)
    np.testing.assert_allclose(a, -q, atol=1e-15)


def test_scalar_time_gives_vectors():
    q, v, a = paper_reference()(1.0)
    assert q.shape == v.shape == a.shape == (2,)


def test_minimum_jerk_starts_and_ends_at_rest():
    ref = REFERENCES["min-jerk"]
    for t in (0.0, 0.5, 2.5, 3.0):
        q, v, a = ref(t)
        np.testing.assert_allclose(v, 0.0, atol=1e-15)
        np.testing.assert_allclose(a, 0.0, atol=1e-15)
    np.testing.assert_allclose(ref(0.0)[0], [0.0, 1.0])
    np.testing.assert_allclose(ref(3.0)[0], [1.0, -0.5])
    np.testing.assert_allclose(ref(1.5)[0], [0.5, 0.25])  # symmetric: halfway at mid-time


def test_via_points_pass_through_their_points():
    ref = REFERENCES["via-points"]
    np.testing.assert_allclose(ref(np.array([0.0, 1.0, 2.5, 4.0]))[0], ref.points, atol=1e-14)
    np.testing.assert_allclose(ref(5.0)[1], 0.0)


@pytest.mark.parametrize("build, needle", [
    (lambda: MinimumJerk([0, 0], [1, 1], duration=0.0), "duration must be a positive"),
    (lambda: MinimumJerk([0, 0], [1, 1, 1], duration=1.0), "goal has 3 entries; expected 2"),
    (lambda: ViaPoints([0.0, 0.0], [[0], [1]]), "increase strictly"),
    (lambda: ViaPoints([0.0], [[0]]), "at least two times"),
    (lambda: Sinusoid(amplitude=[np.nan, 1.0]), "non-finite"),
    (lambda: Constant([[1.0]]), "scalar or a vector"),
])
def test_bad_references_are_rejected(build, needle):
    with pytest.raises(ReferenceSpecError, match=needle):
        build()


def test_a_reference_of_scalars_broadcasts_over_a_robots_joints():
    """Sinusoid(amplitude=0.3) on a 6-dof arm moves every joint the same; a 2-joint one is refused."""
    import lapgrasp

    wide = lapgrasp.Sinusoid(amplitude=0.3, omega=2.0, phase=0.1, offset=-0.2).for_joints(6)
    assert wide.n == 6
    t = np.linspace(0.0, 3.0, 7)
    one = lapgrasp.Sinusoid(amplitude=0.3, omega=2.0, phase=0.1, offset=-0.2)(t)
    for many, single in zip(wide(t), one, strict=True):
        np.testing.assert_array_equal(many, np.repeat(single, 6, axis=1))  # the same arithmetic: bit for bit
    np.testing.assert_array_equal(lapgrasp.Constant(0.1).for_joints(3).q, [0.1, 0.1, 0.1])
    np.testing.assert_array_equal(lapgrasp.MinimumJerk(0.0, 1.0, 2.0).for_joints(2).goal, [1.0, 1.0])
    two = lapgrasp.Sinusoid(amplitude=[0.3, 0.2])
    assert two.for_joints(2) is two
    with pytest.raises(lapgrasp.LapgraspError, match="the reference has 2 joints; the plant has 6"):
        two.for_joints(6)
    via = lapgrasp.ViaPoints([0.0, 1.0], [[0.0], [1.0]])
    with pytest.raises(lapgrasp.LapgraspError, match="the reference has 1 joints; the plant has 2"):
        via.for_joints(2)  # no per-joint scalars to broadcast
