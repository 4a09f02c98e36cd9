"""The replay page a colleague reads: its title, legend, metrics and time, a slider that scrubs the run, a play
button that plays it, and a camera that frames the grasper's wrist; in headless Chromium (Playwright)."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

import lapgrasp
from lapgrasp.viewer import ACTUAL_COLOR, ARROW_COLOR, DESIRED_COLOR, HTML_BUDGET, Viewer

VIEWPORT = {"width": 800, "height": 600}
READOUT = re.compile(r"^t = (\d+\.\d\d) s / (\d+\.\d\d) s$")
METRICS = re.compile(r"joint error RMS (\S+) rad, max (\S+) rad \u00b7 peak torque (\S+) N m")


def _replay(result, path):
    viewer = Viewer(result.robot)
    viewer.record(result)
    viewer.save_html(path)
    assert path.stat().st_size < HTML_BUDGET
    return viewer


@pytest.fixture(scope="module")
def fig8(tmp_path_factory):
    """Two simulated seconds of paper-fig8 (the 2-link plant), its viewer and its page."""
    result = lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 2.0}).run()
    path = tmp_path_factory.mktemp("fig8-page") / "fig8.html"
    return result, _replay(result, path), path


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    """One simulated second of grasper-tremor (the grasper's wrist) without its tremor: a run that tracks."""
    result = lapgrasp.load_scenario("grasper-tremor").with_changes(
        top={"duration": 1.0, "disturbance": {"type": "none"}}).run()
    path = tmp_path_factory.mktemp("wrist-page") / "wrist.html"
    return result, _replay(result, path), path


def _open(browser, path):
    """The page, loaded, its animation parsed; and the list its errors go to."""
    page = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri())
    page.wait_for_function("() => viewer.animator.duration > 0 && document.querySelector('canvas').width > 0",
                           timeout=30_000)  # [ms]
    return page, errors


def _readout(page) -> tuple[float, float]:
    text = page.inner_text("#lapgrasp-time")
    match = READOUT.match(text)
    assert match, text
    return float(match[1]), float(match[2])


def _drawn(page) -> None:
    """Wait for two animation frames: the scene rendered after a change."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def _scrub(page, t: float) -> None:
    """Drag the time slider to ``t`` [s of the animation] (Playwright sets it and fires its input event)."""
    page.locator("#lapgrasp-slider").fill(f"{t:g}")
    page.wait_for_function(f"() => Math.abs(viewer.animator.time - {t}) < 1e-9")
    _drawn(page)


def _scene(page, path) -> np.ndarray:
    """A screenshot of the scene alone (the page's overlays hidden, as FILE.html#bare shows it), RGB ints."""
    from PIL import Image

    page.evaluate("() => document.body.classList.add('lapgrasp-bare')")
    _drawn(page)
    page.screenshot(path=str(path))
    page.evaluate("() => document.body.classList.remove('lapgrasp-bare')")
    with Image.open(path) as img:
        return np.asarray(img.convert("RGB")).astype(int)


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels whose colour differs by more than 30 (sum over r, g, b)."""
    return int((np.abs(a - b).sum(axis=2) > 30).sum())


def _printed_match(printed: str, exact: float, digits: int = 4) -> bool:
    """Whether ``printed`` is ``exact`` to ``digits`` significant digits (within half a unit of the last)."""
    if exact == 0:
        return float(printed) == 0
    unit = 10 ** (math.floor(math.log10(abs(exact))) - digits + 1)
    return abs(float(printed) - exact) <= 0.5 * unit * (1 + 1e-9)


def _rgb(color: int) -> str:
    return f"rgb({color >> 16}, {(color >> 8) & 0xFF}, {color & 0xFF})"


def test_the_page_names_the_run_its_colours_and_its_metrics(browser, fig8, tmp_path):
    result, viewer, path = fig8
    page, errors = _open(browser, path)
    try:
        title = page.title()
        header = page.inner_text("#lapgrasp-header").splitlines()
        legend = page.inner_text("#lapgrasp-legend")
        swatches = page.evaluate("() => Array.from(document.querySelectorAll('#lapgrasp-legend > div')).map(d => "
                                 "[d.innerText, Array.from(d.querySelectorAll('.lg-sw')).map(s => "
                                 "getComputedStyle(s).backgroundColor)])")
        page.screenshot(path=str(tmp_path / "fig8-page.png"))
    finally:
        page.close()
    assert not errors, errors
    controller = result.info["controller"]
    assert title == f"lapgrasp replay: paper-fig8, {controller}"
    assert header[:2] == ["paper-fig8", f"controller: {controller}"]

    m = result.metrics()
    match = METRICS.fullmatch(header[2])
    assert match, header[2]
    for printed, key in zip(match.groups(), ("rms_error", "max_error", "peak_torque"), strict=True):
        assert _printed_match(printed, m[key]), (key, printed, m[key])

    marks = {text.strip(): colours for text, colours in swatches}
    assert marks["actual tip path"] == [_rgb(ACTUAL_COLOR)]  # orange
    assert marks["desired tip path"] == [_rgb(DESIRED_COLOR)]  # blue
    assert marks["ghost: the desired configuration (translucent)"] == [_rgb(DESIRED_COLOR)]
    (arrows,) = [text for text in marks if text.startswith("disturbance torque")]
    assert marks[arrows] == [_rgb(ARROW_COLOR)]
    per_cm, peak = re.search(r": (\S+) N m per cm of arrow \(peak (\S+) N m", arrows).groups()
    scale = viewer._arrow_size([result])[0]  # [m of arrow per N m]
    assert _printed_match(per_cm, 0.01 / scale, 3) and _printed_match(peak, np.abs(result.disturbance).max(), 3)
    assert "RCM" not in legend  # no trocar in this run


def test_the_slider_scrubs_the_replay_and_the_time_follows(browser, fig8, tmp_path):
    result, _, path = fig8
    page, errors = _open(browser, path)
    try:
        duration = page.evaluate("() => viewer.animator.duration")
        assert abs(duration - result.duration) <= 1.0 / 10 + 1e-9  # [s]: within a frame (>= 10 per second)
        _scrub(page, 0.4)  # scrubbing pauses the replay
        assert _readout(page) == (0.40, round(result.t[0] + duration, 2))
        assert page.inner_text("#lapgrasp-play") == "\u25b6 play"
        early = _scene(page, tmp_path / "fig8-0.4s.png")
        _scrub(page, 1.6)
        assert _readout(page)[0] == 1.60
        late = _scene(page, tmp_path / "fig8-1.6s.png")
        _scrub(page, 0.4)
        again = _scene(page, tmp_path / "fig8-0.4s-again.png")

        start = time.monotonic()
        page.click("#lapgrasp-play")  # plays on from 0.4 s, in real time
        _drawn(page)
        assert page.inner_text("#lapgrasp-play") == "\u275a\u275a pause"
        page.wait_for_timeout(500)  # [ms]
        page.click("#lapgrasp-play")
        elapsed = time.monotonic() - start  # [s]: a bound on how long it played
        _drawn(page)  # the readout follows the animator at each frame
        paused = _readout(page)[0]
        page.wait_for_timeout(300)  # [ms]
        still = _readout(page)[0]
        page.screenshot(path=str(tmp_path / "fig8-played.png"))
    finally:
        page.close()
    assert not errors, errors
    moved = _changed(early, late)
    assert moved > 3000, f"the scene at 0.4 s and 1.6 s differs in {moved} pixels only"  # of 480 000
    assert _changed(early, again) < 50  # [px]: the same time shows the same scene
    end = round(result.t[0] + duration, 2)
    assert 0.4 + 0.4 <= paused <= min(0.4 + elapsed + 0.02, end), (paused, elapsed)  # [s]: played in real time
    assert still == paused  # then stopped


def test_the_grasper_s_wrist_fills_a_third_of_the_view_in_two_jaws(browser, wrist, tmp_path):
    import pinocchio as pin

    result, viewer, path = wrist
    robot, viz = viewer._robots["robot"]
    links = {viz.getViewerNodeName(obj, pin.GeometryType.VISUAL): robot.model.frames[obj.parentFrame].name
             for obj in viz.visual_model.geometryObjects}
    shown = ["pitch_link", "gripper", "jaw_1", "jaw_2"]  # the wrist, from the pitch axis to the jaws' tips

    def show(visible: list[str]) -> None:  # only the robot's parts on the links ``visible``
        paths = [(["meshcat", *node.split("/")], links[node] in visible) for node in links]
        paths += [(["meshcat", other], False) for other in ("ghost_robot", "paths", "disturbance")]
        page.evaluate("(paths) => { for (const [p, v] of paths) viewer.scene_tree.find(p).object.visible = v; "
                      "viewer.set_dirty(); }", paths)

    page, errors = _open(browser, path)
    try:
        _scrub(page, 0.5)
        page.screenshot(path=str(tmp_path / "wrist-page.png"))
        show(shown)
        alone = _scene(page, tmp_path / "wrist-alone.png")
        show(["jaw_1"])
        jaw_1 = _scene(page, tmp_path / "jaw_1.png")
        show(["jaw_2"])
        jaw_2 = _scene(page, tmp_path / "jaw_2.png")
    finally:
        page.close()
    assert not errors, errors

    def drawn(img):  # off the background, a vertical gradient: one colour per row
        return np.abs(img - np.median(img, axis=1, keepdims=True)).sum(axis=2) > 40

    rows = np.flatnonzero(drawn(alone).sum(axis=1) >= 3)
    span = (rows[-1] - rows[0] + 1) / alone.shape[0]
    assert span >= 1 / 3, f"the wrist and jaws span {span:.0%} of the view's height"
    assert span < 0.95  # and the whole of them is in view
    masks = [drawn(jaw_1), drawn(jaw_2)]
    assert all(mask.sum() > 500 for mask in masks), [mask.sum() for mask in masks]  # [px]: both in view
    c1, c2 = (img[mask].mean(axis=0) for img, mask in zip((jaw_1, jaw_2), masks, strict=True))
    assert np.abs(c1 - c2).sum() > 60, (c1, c2)  # two colours: the closed pair reads as two jaws


def test_the_ghost_of_a_run_that_tracks_does_not_speckle_the_robot(browser, wrist, tmp_path):
    result, _, path = wrist
    k = int(np.searchsorted(result.t, 0.5))
    assert np.abs(result.error[k]).max() < 1e-3  # [rad]: the ghost all but coincides with the robot
    page, errors = _open(browser, path)
    try:
        _scrub(page, 0.5)
        with_ghost = _scene(page, tmp_path / "wrist-with-ghost.png")
        page.evaluate("() => { viewer.scene_tree.find(['meshcat', 'ghost_robot']).object.visible = false; "
                      "viewer.set_dirty(); }")
        _drawn(page)
        without = _scene(page, tmp_path / "wrist-without-ghost.png")
    finally:
        page.close()
    assert not errors, errors
    robot = np.abs(without - np.median(without, axis=1, keepdims=True)).sum(axis=2) > 40
    assert robot.sum() > 20_000  # [px]: the instrument fills much of the view
    tinted = _changed(with_ghost, without)
    # the ghost's coincident surfaces lose the depth test everywhere: no stipple of blue over the robot
    assert tinted < 0.005 * robot.sum(), f"the ghost changes {tinted} of the robot's {robot.sum()} pixels"
