"""The rejection time means what it says: the error enters the band for good, held to the end of the run.

Its definition (:func:`lapgrasp.loop.rejection_times`) on synthetic error signals; the event it counts from
(a payload's grasp, a step disturbance's onset); streamed in the loop (a batch) equal to recomputed from the
records (a single run); and the tables that show it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import lapgrasp
from lapgrasp.batch import simulate_batch
from lapgrasp.loop import metrics_of
from lapgrasp.results import DEFAULT_BAND, DEFAULT_HOLD, metrics_table

DT = 0.01  # [s]
T = 10.0  # [s]: the hold is its last 2.5 s
BAND = DEFAULT_BAND


def _error(*out: tuple[float, float], t_end: float = T) -> np.ndarray:
    """A one-joint error [rad] of 0.1 rad (out of the band) over the intervals ``out`` [s], 0.001 rad elsewhere."""
    t = np.arange(round(t_end / DT) + 1) * DT
    e = np.full(t.size, 0.001)
    for lo, hi in out:
        e[(t >= lo - 1e-9) & (t < hi - 1e-9)] = 0.1
    return e


def _metrics(e: np.ndarray, k_event: int = 0, hold: float | None = None) -> dict[str, float]:
    """The metrics of the error ``e`` as :meth:`SimulationResult.metrics` recomputes them from records."""
    e = np.asarray(e, float)[:, None]
    zero = np.zeros_like(e)
    steps = e.shape[0] - 1
    return metrics_of(zero, zero, e, zero, zero, None, DT, BAND, math.ceil(0.75 * steps - 1e-9), k_event=k_event,
                      hold=DEFAULT_HOLD if hold is None else hold)


def _rejection(e: np.ndarray, k_event: int = 0, hold: float | None = None) -> float:
    return _metrics(e, k_event, hold)["rejection_time"]


def test_the_default_hold_is_the_last_quarter():
    assert DEFAULT_HOLD == 0.25


def test_enters_leaves_and_reenters_counts_the_last_entry():
    assert _rejection(_error()) == 0.0  # never out of the band
    assert _rejection(_error((0.0, 1.0))) == pytest.approx(1.0, abs=1e-12)
    # in from 1 s, out again over 2-3 s, in for good from 3 s: the last entry, not the first
    assert _rejection(_error((0.0, 1.0), (2.0, 3.0))) == pytest.approx(3.0, abs=1e-12)
    # out again in the last quarter: not settled, however long it was in before
    assert _rejection(_error((0.0, 1.0), (8.0, 8.5))) == math.inf


def test_too_short_a_final_stay_is_not_settled():
    assert _rejection(_error((0.0, 7.5))) == pytest.approx(7.5, abs=1e-12)  # in for 2.5 s: the whole hold
    assert _rejection(_error((0.0, 7.51))) == math.inf  # 2.49 s
    assert _rejection(_error((0.0, 9.87))) == math.inf  # the last 0.13 s of the run: Fig. 7's artefact
    assert _rejection(_error((0.0, 9.87)), hold=0.0) == pytest.approx(9.87, abs=1e-12)  # without a hold
    assert _rejection(_error((0.0, 8.0)), hold=0.1) == pytest.approx(8.0, abs=1e-12)  # a hold of 1 s
    assert _rejection(_error((0.0, T + DT))) == math.inf  # out at the last sample


def test_a_periodic_residual_that_dips_into_the_band_at_the_end_is_not_settled():
    t = np.arange(round(30.0 / DT) + 1) * DT
    e = 0.045 * np.abs(np.sin(t - 29.9))  # 0.045 rad peaks, a dip within the band over the last 0.32 s
    assert e[-20:].max() < BAND < e[-50:].max()
    assert _rejection(e) == math.inf
    assert 29.5 < _rejection(e, hold=0.0) < 29.8  # the old definition: "settled" in the dip
    m = _metrics(e)
    assert m["error_after_settling"] > 0.04  # what the table shows beside "not settled"


def test_an_event_offsets_the_rejection_time():
    grasp = round(3.0 / DT)  # [sample]
    # out until 5 s: 2 s after an event at 3 s
    assert _rejection(_error((0.0, 5.0)), k_event=grasp) == pytest.approx(2.0, abs=1e-12)
    # in before the event and to the end: 0 s after it; and so for an error out only before the event
    assert _rejection(_error(), k_event=grasp) == 0.0
    assert _rejection(_error((0.0, 2.0)), k_event=grasp) == 0.0
    # the event knocks it out (3-4 s), it comes back: 1 s after the event
    assert _rejection(_error((0.0, 1.0), (3.0, 4.0)), k_event=grasp) == pytest.approx(1.0, abs=1e-12)
    # an event in the last quarter leaves no hold after it: not settled
    assert _rejection(_error(), k_event=round(8.0 / DT)) == math.inf


def test_settled_exactly_when_the_error_after_settling_is_within_the_band():
    rng = np.random.default_rng(1)
    for _ in range(200):
        e = np.where(rng.random(round(T / DT) + 1) < rng.random() ** 8, 0.1, 0.001)
        e[: rng.integers(0, e.size)] = 0.1
        m = _metrics(e)
        assert math.isfinite(m["rejection_time"]) == (m["error_after_settling"] <= BAND)


def test_a_hold_outside_the_run_is_refused():
    with pytest.raises(lapgrasp.LapgraspError, match="hold is a fraction of the run in \\[0, 1\\]"):
        _rejection(_error(), hold=1.5)


@pytest.fixture(scope="module")
def step_runs(section5):
    """A step disturbance at 1 s and a payload grasped at 2 s, in 4 s runs on the reference: single runs, a batch."""
    kwargs = dict(duration=4.0, dt=1e-3, integrator="rk4", start="reference")
    ref = lapgrasp.paper_reference()
    step = lapgrasp.StepDisturbance([1.0, 0.5], t0=1.0)
    payload = lapgrasp.Payload(0.1, frame="tip", t0=2.0)
    masses = np.array([0.1, 0.05, 0.0])  # [kg]; the last point grasps nothing: it counts from the onset
    template = lapgrasp.ComputedTorqueTorqueIntegral(section5, lapgrasp.Gains.of(2, 100.0, 20.0, 300.0))
    batch = simulate_batch(section5, template, None, ref, step, payload=payload, payload_mass=masses, band=BAND,
                           **kwargs)
    singles = []
    for mass in masses:
        controller = lapgrasp.ComputedTorqueTorqueIntegral(section5, lapgrasp.Gains.of(2, 100.0, 20.0, 300.0))
        held = lapgrasp.Payload(mass, frame="tip", t0=2.0) if mass else None
        singles.append(lapgrasp.simulate(section5, controller, ref, step, payload=held, **kwargs))
    return batch, singles


def test_streamed_equals_recomputed_from_the_event(step_runs):
    batch, singles = step_runs
    assert [s.info.get("event") for s in singles] == ["payload grasp", "payload grasp", "disturbance onset"]
    assert [s.info.get("event_time") for s in singles] == [2.0, 2.0, 1.0]
    for i, single in enumerate(singles):
        m = single.metrics(band=BAND)
        assert batch.metrics["rejection_time"][i] == pytest.approx(m["rejection_time"], rel=1e-12, abs=1e-12)
    times = batch.metrics["rejection_time"]
    assert np.all((times > 0.1) & (times < 1.0))  # each settles, counted from its own event
    # counted from the event: the time of the last entry into the band, less the event's
    for single, time, event in zip(singles, times, (2.0, 2.0, 1.0), strict=True):
        last_out = int(np.flatnonzero(single.error_norm() > BAND)[-1])
        assert time == pytest.approx(single.t[last_out + 1] - event, abs=1e-12)


def test_a_saved_run_keeps_its_event(step_runs, tmp_path):
    _, singles = step_runs
    single = singles[2]
    single.save(tmp_path, "step")
    loaded = lapgrasp.SimulationResult.load(tmp_path / "step.csv")
    assert loaded.info.get("event") == "disturbance onset" and loaded.info.get("event_time") == 1.0
    assert loaded.rejection_time() == pytest.approx(single.rejection_time(), abs=1e-12) and loaded.rejection_time() > 0


def test_tables_state_the_band_the_hold_and_the_event(step_runs):
    _, singles = step_runs
    table = metrics_table({"grasp": singles[0], "onset": singles[2]})
    head = table.splitlines()[0]
    assert "rejection time [s] to 0.01 rad, held the last 25 % of the run" in head
    assert "max error after settling [rad]" in head
    assert " after the payload grasp at 2 s |" in table and " after the disturbance onset at 1 s |" in table
    assert "through at least the last 25 % of the run" in table  # the note under it
    never = metrics_table({"tight": singles[2]}, 1e-12)
    assert "| not settled |" in never


def test_an_edited_event_time_is_refused_in_one_line(step_runs):
    _, singles = step_runs
    edited = singles[2].with_changes(info=dict(singles[2].info) | {"event_time": "soon"})
    with pytest.raises(lapgrasp.LapgraspError, match="event_time must be a finite time in s, got 'soon'"):
        edited.metrics()
