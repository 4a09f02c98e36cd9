"""lapgrasp tune: the session behind the page, and the page itself in headless Chromium (Playwright).

The session tests check the settings, the scenario they make and the poles
without a browser. The page tests start ``lapgrasp tune`` as a user would (a
subprocess on a free loopback port), drive it through BokehJS's own document
(the channel the sliders use) and read what it shows from the DOM.
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import lapgrasp
from lapgrasp.analysis import ErrorDynamics
from lapgrasp.controllers import CONTROLLERS
from lapgrasp.results import DEFAULT_BAND
from lapgrasp.scenarios import load_scenario
from lapgrasp.tuning import TuneError, TuneSession, _slider_value

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from tune_latency import TuneServer, measure, open_page  # noqa: E402

# -- the session ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def fig7() -> TuneSession:
    return TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 2.0}))


def test_a_session_starts_from_its_scenario_and_reproduces_it(fig7):
    base = load_scenario("paper-fig7").with_changes(top={"duration": 2.0})
    assert fig7.law == "computed-torque-integral"
    np.testing.assert_array_equal(fig7.gains["kp"], base.build()[1].gains.kp)
    # untouched settings run the base scenario itself, to the last bit
    assert fig7.run().metrics == base.run().metrics(fig7.band)


def test_settings_are_checked_and_a_refused_one_changes_nothing(fig7):
    before = {k: v.copy() for k, v in fig7.gains.items()}
    for name, value, needle in [
        ("kp", math.nan, "finite"), ("kp", "abc", "must be a number"), ("kd", -1.0, "outside"),
        ("ki", 1e300, "outside"), ("tremor_amplitude", -0.1, "tremor_amplitude must be between 0 and 1 rad"),
        ("bogus", 1.0, "no setting"),
        ("law", "lqr", "not one this plant runs"),
    ]:
        with pytest.raises(TuneError, match=needle):
            fig7.set(name, value)
    for k, v in before.items():
        np.testing.assert_array_equal(fig7.gains[k], v)
    for value in (math.nan, math.inf, 1e300, -1e300, "x", None):  # what a page can send for a log slider
        with pytest.raises(TuneError):
            _slider_value("kp", value)
    assert _slider_value("kp", 2.0) == 100.0


def test_the_poles_are_the_error_dynamics_and_unstable_gains_still_simulate():
    session = TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 1.0}))
    session.set("ki", 50.0)  # kd kp = 10.08 < ki: Routh-Hurwitz fails
    poles, stable = session.poles()
    assert not stable
    for j in range(session.n):
        expected = np.sort_complex(ErrorDynamics(session.gains["kp"][j], session.gains["kd"][j], 50.0).poles())
        np.testing.assert_allclose(poles[j], expected, rtol=0, atol=1e-12)  # the law's loop, sorted
    outcome = session.run()
    assert outcome.result is not None and "Routh-Hurwitz" in outcome.message
    assert outcome.metrics["rms_error"] > 0


def test_a_diverging_run_says_where(tmp_path):
    session = TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 30.0}))
    session.set("ki", 1e4)
    session.set("kd", 0.1)
    outcome = session.run()
    assert outcome.result is not None and outcome.message.startswith("diverged:"), outcome.message
    assert "after t =" in outcome.message


def test_every_law_and_setting_reaches_the_run(tmp_path):
    session = TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 2.0}))
    base = session.run().metrics["rms_error"]
    for name, value in (("disturbance_scale", 3.0), ("model_scale", 1.3), ("tremor_amplitude", 0.005)):
        s = TuneSession(session.scenario)
        s.set(name, value)
        assert s.run().metrics["rms_error"] != base, name
    for law in session.laws:
        s = TuneSession(session.scenario)
        s.set("law", law)
        outcome = s.run()
        assert outcome.message == "", (law, outcome.message)
        assert outcome.result.info["controller"].startswith(CONTROLLERS[law].name), law


def test_a_saved_scenario_runs_to_the_same_metrics(tmp_path):
    session = TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 2.0}))
    session.set("kp", 7.0)
    session.set("ki", 2.0, joint=1)
    session.set("model_scale", 1.2)
    session.set("disturbance_scale", 0.5)
    shown = session.run().metrics
    path = session.save(tmp_path, "tuned")
    assert path == tmp_path / "tuned.toml"
    assert load_scenario(path).run().metrics(session.band) == shown
    for bad in ("../escape", "/etc/passwd", "", ".hidden"):
        with pytest.raises(lapgrasp.LapgraspError, match="plain file name"):
            session.save(tmp_path, bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuned.toml"]
    own = TuneSession(load_scenario(path))  # tuning a scenario file: saving over it is refused, it is kept
    with pytest.raises(lapgrasp.LapgraspError, match="is also an input"):
        own.save(tmp_path, "tuned")
    assert load_scenario(path).run().metrics(session.band) == shown


def test_save_refuses_a_file_it_did_not_write_and_validates_first(tmp_path):
    session = TuneSession(load_scenario("paper-fig7").with_changes(top={"duration": 1.0}))
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'not a scenario'\n")
    with pytest.raises(TuneError, match="exists and this page did not write it"):
        session.save(tmp_path, "pyproject")
    assert (tmp_path / "pyproject.toml").read_text() == "[project]\nname = 'not a scenario'\n"  # untouched
    first = session.save(tmp_path, "mine")
    session.set("kp", 5.0)
    assert session.save(tmp_path, "mine") == first  # its own file: saving again replaces it
    assert load_scenario(first).spec["controller"]["kp"] == [5.0, 5.0]


def test_a_scenario_with_a_per_joint_reference_tremor_is_tunable():
    base = load_scenario("paper-fig7").with_changes(top={"duration": 1.0},
                                                   reference={"tremor": {"amplitude": [0.001, 0.004], "seed": 1}})
    session = TuneSession(base)
    assert session.tremor_amplitude == 0.004  # one slider: the largest
    assert session.run().message == ""


def test_the_observer_is_offered_only_where_it_runs():
    from lapgrasp.scenarios import from_mapping

    grasper = TuneSession(from_mapping({"duration": 0.01, "dt": 1e-4, "robot": {"source": "lapgrasp"},
                                        "controller": {"type": "computed-torque", "kp": 100.0, "kd": 20.0},
                                        "reference": {"type": "constant", "q": 0.0}}))
    assert grasper.robot.has_mimic_joints
    assert "computed-torque-observer" not in grasper.laws  # the momentum observer refuses the mimic jaw
    assert "computed-torque-observer" in TuneSession(load_scenario("grasper-tremor")).laws  # the wrist alone
    assert "computed-torque-observer" in TuneSession(load_scenario("paper-fig7")).laws


# -- the page ----------------------------------------------------------------------


def _listening(port: int) -> list[str]:
    """Local addresses listening on ``port``, from /proc/net (hex, as the kernel writes them)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            host, hexport = fields[1].rsplit(":", 1)
            if int(hexport, 16) == port and fields[3] == "0A":  # LISTEN
                out.append(host)
    return out


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = TuneServer("paper-fig7", tmp_path_factory.mktemp("tuned"))
    yield srv
    srv.stop()


#: JS: the document's model called ``name``.
MODEL = "(name) => Bokeh.documents[0].get_model_by_name(name)"


def _open(browser, url):
    return open_page(browser, url)


def _readout(page) -> dict[str, tuple[str, float]]:
    """The readout table's rows from the page: key -> (text shown, exact value)."""
    data = page.evaluate(f"() => {{ const d = ({MODEL})('readout').data; "
                         "return [Array.from(d.key), Array.from(d.text), Array.from(d.value)]; }")
    return {k: (t, float("nan") if v is None else float(v)) for k, t, v in zip(*data, strict=True)}


def _runs(page) -> int:
    return int(_readout(page)["run"][1])


def _metrics(page) -> dict[str, float]:
    return {k: v for k, (_, v) in _readout(page).items() if k not in ("run", "problem", "routh_hurwitz", "band")}


def _set(page, name: str, value) -> int:
    """Set a control through BokehJS, as the slider does when released; wait for the next run."""
    before = _runs(page)
    page.evaluate(f"([name, value]) => {{ const m = ({MODEL})(name); m.value = value; "
                  "if ('value_throttled' in m.properties) m.value_throttled = value; }", [name, value])
    page.wait_for_function(f"() => ({MODEL})('readout').data.value[0] > {before}", timeout=60000)
    return _runs(page)


def _column(page, source: str, column: str) -> list[float]:
    return page.evaluate(f"([s, c]) => Array.from(({MODEL})(s).data[c])", [source, column])


def test_the_page_loads_and_moving_ki_changes_metrics_and_error(browser, server):
    page = _open(browser, server.url)
    assert "lapgrasp tune: paper-fig7" in page.inner_text("h2")
    assert _readout(page)["band"] == ("0.01", DEFAULT_BAND)  # the one default band, stated on the page
    assert "RMS error" in page.inner_text(".slick-viewport")  # the table, as drawn
    before, error_before = _metrics(page), _column(page, "run", "e1")
    _set(page, "ki", math.log10(3.0))
    after, error_after = _metrics(page), _column(page, "run", "e1")
    assert after["rms_error"] != before["rms_error"]
    assert len(error_after) == len(error_before) and error_after != error_before
    page.close()


def test_a_pinned_run_stays_while_the_gains_move(browser, server):
    page = _open(browser, server.url)
    page.click("text=Compare with this run")
    page.wait_for_function(f"() => ({MODEL})('pinned').data['e0'].length > 0")
    pinned = _column(page, "pinned", "e0")
    _set(page, "kp", math.log10(8.0))
    assert _column(page, "pinned", "e0") == pinned
    assert _column(page, "run", "e0") != pinned
    page.close()


def test_the_page_shows_the_error_dynamics_poles_and_the_verdict(browser, server):
    page = _open(browser, server.url)
    _set(page, "ki", math.log10(20.0))  # kd kp = 10.08 < 20: unstable, shown in red, still simulated
    real, imag = _column(page, "poles", "re"), _column(page, "poles", "im")
    shown = sorted(zip(real, imag, strict=True))
    session = TuneSession(load_scenario("paper-fig7"))
    session.set("ki", 20.0)
    expected = sorted((p.real, p.imag) for ps in session.poles()[0] for p in ps)
    np.testing.assert_allclose(shown, expected, rtol=0, atol=1e-9)
    assert _readout(page)["routh_hurwitz"][0].startswith("UNSTABLE")
    cell = page.locator(".slick-cell span", has_text=re.compile("^UNSTABLE"))
    assert cell.evaluate("e => getComputedStyle(e).color") == "rgb(192, 0, 0)"
    assert _metrics(page)["rms_error"] > 0  # simulated anyway
    page.close()


def test_the_saved_scenario_reproduces_the_shown_metrics(browser, server, tmp_path):
    page = _open(browser, server.url)
    _set(page, "kd", math.log10(5.0))
    shown = _metrics(page)
    page.locator("input[type=text]").fill("from-the-page")
    page.locator("input[type=text]").press("Enter")
    page.click("text=Save scenario")
    page.wait_for_function(f"() => ({MODEL})('saved').text.includes('data-path')", timeout=60000)
    path = Path(page.locator(".saved").get_attribute("data-path"))
    assert path.name == "from-the-page.toml"
    rerun = load_scenario(path).run().metrics(DEFAULT_BAND)  # the page's band
    for key, value in shown.items():  # the page's exact numbers, not its rounded text
        assert rerun[key] == value or (math.isnan(rerun[key]) and math.isnan(value)), key
    page.close()


def test_bad_values_through_the_page_are_shown_and_the_server_lives(browser, server):
    page = _open(browser, server.url)
    for i, (name, value) in enumerate((("kp", float("nan")), ("kd", -1e300), ("ki", 1e300),
                                       ("tremor_amplitude", -5.0), ("model_scale", float("inf")))):
        before = _runs(page)
        page.evaluate(f"([n, v]) => {{ ({MODEL})(n).value_throttled = v; }}", [name, value])
        page.wait_for_function(f"() => ({MODEL})('readout').data.text[1].includes('not applied')", timeout=30000)
        assert _runs(page) == before, name  # refused, not simulated
        assert name in _readout(page)["problem"][0]
        _set(page, "kp", math.log10(2.4 + 0.1 * i))  # the server still runs, and the notice goes
        assert _readout(page)["problem"][0] == "none"
    page.evaluate(f"() => {{ ({MODEL})('law').value = 'no-such-law'; }}")
    page.wait_for_function(f"() => ({MODEL})('readout').data.text[1].includes('not applied')", timeout=30000)
    page.close()


def test_two_tabs_tune_independently(browser, server):
    a, b = _open(browser, server.url), _open(browser, server.url)
    b_before = _metrics(b)
    _set(a, "ki", math.log10(0.2))
    time.sleep(0.5)
    assert _metrics(b) == b_before
    assert _metrics(a)["rms_error"] != b_before["rms_error"]
    a.close()
    b.close()


def test_the_replay_is_the_current_run(browser, server):
    page = _open(browser, server.url)
    run = _set(page, "kp", math.log10(3.0))
    page.wait_for_function(f"() => {{ const t = ({MODEL})('replay').text; "
                           f"const m = t.match(/data-run=\"(\\d+)\"/); return m && Number(m[1]) >= {run}; }}",
                           timeout=90000)
    frame = page.frame_locator("iframe.replay")
    frame.locator("canvas").first.wait_for(timeout=60000)  # Meshcat's WebGL scene, drawn
    page.close()


def test_the_server_listens_on_loopback_only_unless_told(server, tmp_path):
    assert _listening(server.port) == ["0100007F"], _listening(server.port)  # 127.0.0.1, nothing else
    everywhere = TuneServer("paper-fig6", tmp_path, host="0.0.0.0")
    try:
        assert _listening(everywhere.port) == ["00000000"]  # --host 0.0.0.0: every interface, as asked
    finally:
        everywhere.stop()
    assert "is not a loopback address" in "".join(everywhere.lines)


def test_the_latency_measurement_times_real_updates(browser, server):
    """benchmarks/tune_latency.py's measurement (make bench reports the figures): each move is a new run."""
    times = measure(browser, server.url, moves=3)
    assert len(times) == 3 and all(0 < data <= painted for data, painted in times), times


def test_an_arm_whose_visual_meshes_pass_the_budget_is_replayed_from_its_collision_meshes():
    from lapgrasp.tuning import REPLAY_BUDGET, replay_page

    res = load_scenario("panda-tremor").with_changes(top={"duration": 0.5}).run()
    page = replay_page(res)  # the Panda's visual meshes alone are 10 MB
    assert len(page) <= REPLAY_BUDGET * 1.05  # [bytes]: the page fits what a tuning page embeds


def test_a_scenario_with_anti_windup_still_offers_the_laws_without_an_integral():
    scenario = load_scenario("paper-fig7").with_changes(controller={"saturate": True, "anti_windup": "conditional"},
                                                        top={"duration": 0.5})
    session = TuneSession(scenario)
    assert {"computed-torque", "computed-torque-observer"} <= set(session.laws)  # anti-windup is the integrals'
    session.set("law", "computed-torque")
    assert "anti_windup" not in session.spec()["controller"]
    assert session.run().result is not None
