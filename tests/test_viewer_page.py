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
from lapgrasp.viewer.scene import arrow_size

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
    page.wait_for_function("() => viewer.animator.duration > 0 && document.querySelector('canvas').width > 0 "
                           "&& !document.getElementById('lapgrasp-legend').hidden", timeout=30_000)  # [ms]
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
    per_cm, peak, length, share, reach = re.search(r": (\S+) N m per cm of arrow \(peak (\S+) N m: (\S+) cm, "
                                                   r"(\d+)% of the robot's (\S+) m reach\)", arrows).groups()
    scale = arrow_size(result.robot, [result])[0]  # [m of arrow per N m]
    assert _printed_match(per_cm, 0.01 / scale, 3) and _printed_match(peak, np.abs(result.disturbance).max(), 3)
    assert (float(length), int(share), float(reach)) == (40.0, 20, 2.0)  # [cm], [%], [m]: the two 1 m links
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


# -- what a colleague reads alone: a grey robot, a path seen face on, the live page as the replay -------------

#: The material colours (``rrggbb``) under each scene node of ``paths``, from the page's three.js scene.
MATERIALS = """(paths) => {
  const out = {};
  for (const [key, path] of Object.entries(paths)) {
    const colours = new Set();
    viewer.scene_tree.find(path).object.traverse(o => {
      (Array.isArray(o.material) ? o.material : o.material ? [o.material] : []).forEach(
        m => { if (m.color) { colours.add(m.color.getHexString()); } });
    });
    out[key] = Array.from(colours);
  }
  return out;
}"""
#: Where the vertices of a scene node's lines and meshes fall on the screen (normalized device coordinates),
#: and where they are in the world (the scene's frame, z up: the camera looks at its origin).
PROJECTED = """(path) => {
  const node = viewer.scene_tree.find(path).object, out = [], v = new MeshCat.THREE.Vector3();
  viewer.camera.updateMatrixWorld();
  node.updateMatrixWorld(true);
  node.traverse(o => {
    const a = o.geometry && o.geometry.attributes.position;
    if (!a) { return; }
    for (let i = 0; i < a.count; i++) {
      v.fromBufferAttribute(a, i).applyMatrix4(o.matrixWorld);
      const world = [v.x, v.y, v.z];
      v.project(viewer.camera);
      out.push([v.x, v.y, v.z, ...world]);
    }
  });
  return out;
}"""


def projected(page, path: list[str], viewport=VIEWPORT) -> np.ndarray:
    """The vertices of scene node ``path`` on the screen: pixels (x right, y down) and depth (-1 to 1), then
    their world positions [m]."""
    ndc = np.array(page.evaluate(PROJECTED, path))
    return np.c_[(ndc[:, 0] + 1) / 2 * viewport["width"], (1 - ndc[:, 1]) / 2 * viewport["height"], ndc[:, 2:]]


def hull_area(points: np.ndarray) -> float:
    """The area of the convex hull of 2-D points (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.round(points, 6)))

    def turn(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    h = np.array(lower[:-1] + upper[:-1])
    return 0.5 * abs(float(np.dot(h[:, 0], np.roll(h[:, 1], 1)) - np.dot(h[:, 1], np.roll(h[:, 0], 1))))


def proportion(points: np.ndarray) -> float:
    """The points' smallest spread over their largest (the ratio of the two largest singular values)."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return float(s[1] / s[0])


@pytest.fixture(scope="module")
def fig8_long(tmp_path_factory):
    """Eight simulated seconds of paper-fig8: the tip's two loops, in the arm's plane."""
    result = lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 8.0}).run()
    path = tmp_path_factory.mktemp("fig8-long") / "fig8-long.html"
    return result, _replay(result, path), path


def _grey(hexes) -> bool:
    return all(h[0:2] == h[2:4] == h[4:6] for h in hexes)


@pytest.mark.parametrize("run", ["fig8_long", "wrist"])
def test_the_robot_is_grey_and_the_tip_path_faces_the_camera(browser, run, request, tmp_path):
    import pinocchio as pin

    from lapgrasp.viewer import RCM_COLORS

    result, viewer, path = request.getfixturevalue(run)
    robot, viz = viewer._robots["robot"]
    links: dict[str, list[list[str]]] = {}
    for obj in viz.visual_model.geometryObjects:
        node = ["meshcat", *viz.getViewerNodeName(obj, pin.GeometryType.VISUAL).split("/")]
        links.setdefault(robot.model.frames[obj.parentFrame].name, []).append(node)
    nodes = {f"{link}#{i}": node for link, group in links.items() for i, node in enumerate(group)}
    nodes |= {"actual": ["meshcat", "paths", "robot", "actual"], "desired": ["meshcat", "paths", "robot", "desired"],
              "arrows": ["meshcat", "disturbance", "robot"]}
    page, errors = _open(browser, path)
    try:
        _scrub(page, result.duration / 2)
        colours = page.evaluate(MATERIALS, nodes)
        page.screenshot(path=str(tmp_path / f"{run}-page.png"))
        _scene(page, tmp_path / f"{run}-scene.png")
        screen = projected(page, nodes["desired"])
        camera = np.array(page.evaluate("() => viewer.camera.getWorldPosition(new MeshCat.THREE.Vector3()).toArray()"))
    finally:
        page.close()
    assert not errors, errors

    # the colours, from the scene's own materials: greys for the robot, the hues for what they mean
    meaning = {f"{c:06x}" for c in (ACTUAL_COLOR, DESIRED_COLOR, ARROW_COLOR, *RCM_COLORS.values())}
    robot_colours = {h for key, hexes in colours.items() if "#" in key for h in hexes}
    assert robot_colours and _grey(robot_colours), colours
    assert not robot_colours & meaning
    assert colours["actual"] == [f"{ACTUAL_COLOR:06x}"] and colours["desired"] == [f"{DESIRED_COLOR:06x}"]
    assert colours["arrows"] == [f"{ARROW_COLOR:06x}"]
    if run == "fig8_long":  # the links the URDF draws blue and orange, as the paths are: two greys now
        shades = {link: {h for key, hexes in colours.items() if key.startswith(f"{link}#") for h in hexes}
                  for link in ("link1", "link2")}
        assert shades["link1"] != shades["link2"], shades

    # the desired tip path, on the screen: in view, with an area, and in its own proportions (not edge-on)
    xy, depth, world = screen[:, :2], screen[:, 2], screen[:, 3:]
    normal = np.linalg.svd(world - world.mean(axis=0))[2][2]
    view = np.degrees(np.arccos(abs(normal @ camera) / np.linalg.norm(camera)))  # the camera looks at the origin
    assert view == pytest.approx(20.0, abs=1.0)  # along the path's normal, tipped 20 degrees (the wrist was at 63)
    assert np.all((xy >= 0) & (xy <= [VIEWPORT["width"], VIEWPORT["height"]])) and np.all(np.abs(depth) < 1)
    box = np.prod(xy.max(axis=0) - xy.min(axis=0))
    assert hull_area(xy) >= 0.2 * box, (hull_area(xy), box)
    in_plane = proportion(result.tip_ref)
    assert proportion(xy) >= 0.8 * in_plane, (proportion(xy), in_plane)  # a sliver of it would be far thinner


def test_the_live_page_says_what_the_replay_says(browser, tmp_path):
    """The page a viewer server serves at its address (:func:`lapgrasp.viewer.live_html`) reads the same title,
    heading, legend and time from the scene as the replay."""
    import threading
    import urllib.request

    from lapgrasp.viewer import live_html

    result = lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 1.0}).run()

    def say(page):
        return {"title": page.title(), "header": page.inner_text("#lapgrasp-header"),
                "legend": page.inner_text("#lapgrasp-legend"),
                "marks": page.evaluate("() => Array.from(document.querySelectorAll('.lg-sw')).map(s => "
                                       "[s.className, getComputedStyle(s).backgroundColor])")}

    errors: list[str] = []
    with Viewer(result.robot, live=True) as viewer:
        for path in ("", "index.html"):  # the server's own page, under either name
            with urllib.request.urlopen(viewer.url + path, timeout=10) as response:  # noqa: S310 - loopback
                assert response.read().decode() == live_html()
        page = browser.new_page(viewport=VIEWPORT)
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            page.goto(viewer.url)
            page.wait_for_function("() => document.title === 'lapgrasp replay'", timeout=30_000)  # its scene came
            player = threading.Thread(target=viewer.play, args=(result,), kwargs={"speed": 0.5})
            player.start()
            end = f"{result.t[viewer._frames(result, 30.0)[-1]]:.2f} s"  # play()'s last frame, at 30 per second
            try:  # during the play, the time of the pose shown
                page.wait_for_function(f"() => /^t = 0\\.[2-7]\\d s \\/ {end}$/.test("
                                       "document.getElementById('lapgrasp-time').textContent)", timeout=30_000)
                page.screenshot(path=str(tmp_path / "live-playing.png"))
            finally:
                player.join()
            page.wait_for_function("() => document.getElementById('lapgrasp-time').textContent === "
                                   f"'t = {end} / {end}'")  # the last frame's
            viewer.record(result)  # left for scrubbing, as `lapgrasp view --live` does
            page.wait_for_function("() => viewer.animator.duration > 0")
            _scrub(page, 0.4)
            live, live_time = say(page), _readout(page)
            page.screenshot(path=str(tmp_path / "live-recorded.png"))
        finally:
            page.close()
        replay, replay_errors = _open(browser, viewer.save_html(tmp_path / "replay.html"))
        try:
            _scrub(replay, 0.4)
            recorded, recorded_time = say(replay), _readout(replay)
        finally:
            replay.close()
    assert not errors and not replay_errors, (errors, replay_errors)
    assert live == recorded
    assert live["title"] == f"lapgrasp replay: paper-fig8, {result.info['controller']}"
    assert live["header"].startswith("paper-fig8\n") and "actual tip path" in live["legend"]
    assert live_time == recorded_time and live_time[0] == 0.40
