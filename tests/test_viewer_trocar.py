"""The viewer through a trocar: the wall, the ring, the RCM and the shaft line, in a page under 5 MB."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from conftest import CHROMIUM_ARGS

import lapgrasp
from lapgrasp import viewer as viewer_module
from lapgrasp.viewer import RCM_COLORS, RCM_GREEN_BELOW, RCM_YELLOW_BELOW, Viewer, ViewerError, rcm_band, rcm_color
from lapgrasp.viewer.page import Swatch
from lapgrasp.viewer.trocar import entry_direction

BANDS = {"green": "green_below_50um", "yellow": "yellow_50_to_100um", "red": "red_above_100um"}


@pytest.fixture(scope="module")
def trocar():
    """One simulated second of panda-trocar-suture (the approach, through the trocar)."""
    return lapgrasp.load_scenario("panda-trocar-suture").with_changes(top={"duration": 1.0}).run()


@pytest.fixture(scope="module")
def replay(trocar, tmp_path_factory):
    """The recorded viewer and its saved page."""
    viewer = Viewer(trocar.robot)
    frames = viewer.record(trocar)
    return viewer, viewer.save_html(tmp_path_factory.mktemp("trocar") / "trocar.html"), frames


def _node(viewer: Viewer, path: str):
    from meshcat.servers.tree import find_node

    return find_node(viewer.window.tree, ["meshcat"] + [p for p in path.split("/") if p])


def _unpack(packed: bytes) -> dict:
    import umsgpack

    return umsgpack.unpackb(packed)


def _matrix(node) -> np.ndarray:
    return np.array(_unpack(node.transform)["matrix"]).reshape(4, 4).T  # three.js: column-major


def test_the_shaft_line_colour_follows_the_rcm_error_bands():
    assert (RCM_GREEN_BELOW, RCM_YELLOW_BELOW) == (5e-5, 1e-4)  # [m]: 0.05 mm, 0.1 mm
    for error, band in ((0.0, "green"), (4.99e-5, "green"), (5e-5, "yellow"), (7.5e-5, "yellow"), (1e-4, "yellow"),
                        (1.0001e-4, "red"), (1e-2, "red"), (np.inf, "red"), (np.nan, "red")):
        assert rcm_band(error) == band, error
        assert rcm_color(error) == RCM_COLORS[band]
    assert len(set(RCM_COLORS.values())) == 3  # three distinct colours


def test_a_bad_geometry_is_refused_with_the_choices(trocar):
    with pytest.raises(ViewerError, match="geometry must be one of 'auto', 'visual', 'collision', got 'mesh'"):
        Viewer(trocar.robot, geometry="mesh")


def test_the_replay_is_under_5_mb_and_draws_the_wall_ring_rcm_and_shaft_line(trocar, replay):
    viewer, path, frames = replay
    assert path.stat().st_size < 5e6  # [bytes]: the Panda's visual meshes alone make 14 MB
    assert frames >= 10  # [frames]: at least MIN_FPS over the simulated second
    assert viewer.simplified == [f"panda_link{i}" for i in range(8)]  # the arm's .dae meshes, not the grasper's
    page = path.read_text()
    controller = trocar.info["controller"]
    assert controller.startswith("task-space")
    assert (f"<title>lapgrasp replay: panda-trocar-suture, {controller} "
            "(collision meshes for panda_link0-7)</title>") in page
    assert viewer_module.rcm_legend() == ("shaft line at the trocar, RCM error: green < 0.05 mm, yellow 0.05-0.1 mm, "
                                          "red > 0.1 mm")
    rcm_line = viewer.window.legend[-1]  # the colour of each band beside its range
    assert [p.color for p in rcm_line if isinstance(p, Swatch)] == [RCM_COLORS[b] for b in BANDS]

    point, entry = np.array(trocar.info["rcm"]), entry_direction(trocar)
    np.testing.assert_allclose(entry, [0.0, 0.0, -1.0], atol=1e-12)  # the scenario's entry, straight down
    for name, kind in (("wall", "BoxGeometry"), ("ring", "TorusGeometry"), ("rcm_point", "SphereGeometry")):
        node = _node(viewer, f"trocar/robot/{name}")
        assert node.object is not None, name
        assert _unpack(node.object)["object"]["geometries"][0]["type"] == kind
        T = _matrix(node)
        np.testing.assert_allclose(T[:3, 3], point, atol=1e-12)  # [m]: at the trocar
        if name != "rcm_point":
            assert abs(T[:3, 2] @ entry) > 1 - 1e-12  # its z (the wall's normal, the ring's axis) along the entry
    box = _unpack(_node(viewer, "trocar/robot/wall").object)["object"]["geometries"][0]
    assert box["width"] == box["height"] == 0.3 and box["depth"] <= 0.005  # [m]: a thin 0.3 m square

    line = _node(viewer, "trocar/robot/shaft_line")
    assert set(line) == set(BANDS.values())  # one child per colour band, named with its range
    T = _matrix(line)
    error0 = float(trocar.rcm_error[0])
    axis, centre = T[:3, 1], T[:3, 3]  # meshcat's cylinders run along y
    assert abs(np.linalg.norm(centre - point) - error0) < 1e-9  # [m]: centred where the axis passes the trocar
    assert abs(axis @ (centre - point)) < 1e-9  # [m]: that point is the nearest to the trocar
    shown = [band for band, child in BANDS.items()
             if [_unpack(p) for p in line[child].properties][-1]["value"] is True]
    assert shown == [rcm_band(error0)]


def test_the_animated_shaft_line_shows_the_band_of_each_frame(trocar, replay):
    viewer = replay[0]
    animations = _unpack(viewer.window.tree.animation)["animations"]  # meshcat sends it to the root
    clips = {a["path"]: a["clip"] for a in animations}
    line = clips["/meshcat/trocar/robot/shaft_line"]
    step = int(round(1.0 / (line["fps"] * trocar.dt)))  # samples per animation frame
    moved = {t["name"]: len(t["keys"]) for t in line["tracks"]}
    assert moved[".position"] == replay[2] and moved[".quaternion"] == replay[2]  # one pose per frame
    seen = set()
    for band, child in BANDS.items():
        (track,) = clips[f"/meshcat/trocar/robot/shaft_line/{child}"]["tracks"]
        assert track["name"] == ".visible" and track["type"] == "boolean"
        for key in track["keys"]:  # keys where a band changes (discrete: held until the next key)
            expected = rcm_band(float(trocar.rcm_error[int(key["time"]) * step])) == band
            assert key["value"] is expected, (band, key)
            seen |= {band} if expected else set()
    bands = {rcm_band(float(e)) for e in trocar.rcm_error[::step]}
    assert seen == bands and bands <= {"green", "yellow"}  # this run stays within 0.1 mm of the trocar


def test_without_an_entry_the_wall_faces_the_tip(trocar):
    info = {k: v for k, v in trocar.info.items() if k != "entry"}
    bare = dataclasses.replace(trocar, info=info)
    towards = np.mean(trocar.tip, axis=0) - np.array(trocar.info["rcm"])
    np.testing.assert_allclose(entry_direction(bare), towards / np.linalg.norm(towards), atol=1e-12)
    assert entry_direction(bare) @ np.array([0.0, 0.0, -1.0]) > 0.9  # the tip is below the trocar, within 25 deg


def test_the_camera_frames_the_suturing_region_and_the_legend_states_the_wall(trocar, replay):
    from lapgrasp.viewer.camera import FRAME_DISTANCE, TROCAR_MIN_SIZE

    viewer = replay[0]
    points = np.vstack([trocar.tip, trocar.tip_ref])
    lo, hi = points.min(axis=0), points.max(axis=0)
    shift = _matrix(_node(viewer, ""))[:3, 3]  # the scene is shifted to bring the camera's target to the origin
    np.testing.assert_allclose(-shift, (lo + hi) / 2, atol=1e-12)  # [m]: the tip path's centre, not the arm's
    camera = [_unpack(p) for p in viewer.window.tree["Cameras"]["default"]["rotated"]["<object>"].properties]
    position = [c["value"] for c in camera if c["property"] == "position"][-1]
    expected = FRAME_DISTANCE * max(float(np.linalg.norm(hi - lo)), TROCAR_MIN_SIZE)
    assert np.linalg.norm(position) == pytest.approx(expected)  # [m]: 4.4 cm, where the whole arm put it at 71 cm
    wall = [line for line in viewer.window.legend if "abdominal wall" in "".join(map(str, line))]
    (line,) = wall
    assert [p for p in line if isinstance(p, Swatch)][0] == Swatch("plane", viewer_module.WALL_COLOR)
    assert ("abdominal wall: the plane through the trocar at (0.35, 0, 0.28) m, normal (0, 0, -1) into the body"
            in "".join(p for p in line if isinstance(p, str)))


def test_the_page_shows_the_suturing_region_the_instrument_and_the_wall(chromium, trocar, replay, tmp_path):
    from PIL import Image
    from playwright.sync_api import sync_playwright  # a test dependency: installed wherever the tests are
    from test_viewer import grey_pixels
    from test_viewer_page import PROJECTED

    path = replay[1]
    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(path.as_uri())
            page.wait_for_selector("canvas", timeout=30_000)  # [ms]: meshcat's WebGL canvas
            page.wait_for_function("() => { const c = document.querySelector('canvas'); return c.width > 0 && "
                                   "c.height > 0 && !document.getElementById('lapgrasp-legend').hidden; }",
                                   timeout=30_000)
            page.wait_for_timeout(1500)  # [ms]: the scene parsed and drawn, the animation under way
            page.screenshot(path=str(tmp_path / "trocar-page.png"))  # as a colleague sees it
            legend = page.inner_text("#lapgrasp-legend")
            header = page.inner_text("#lapgrasp-header")
            ndc = np.array(page.evaluate(PROJECTED, ["meshcat", "paths", "robot", "actual"]))
            page.evaluate("() => document.body.classList.add('lapgrasp-bare')")  # the scene alone, for its pixels
            page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            shot = tmp_path / "trocar.png"
            page.screenshot(path=str(shot))
        finally:
            browser.close()
    assert not errors, errors  # every object parsed (the torus is three.js's own, not meshcat's)
    assert "shaft line at the trocar, RCM error: green < 0.05 mm, yellow 0.05-0.1 mm, red > 0.1 mm" in legend
    assert "abdominal wall: the plane through the trocar" in legend
    assert "actual tip path" in legend and "ghost" not in legend and "disturbance" not in legend  # none drawn
    assert header.splitlines()[:2] == ["panda-trocar-suture", f"controller: {trocar.info['controller']}"]
    printed = re.search(r"max RCM error (\S+) mm", header)[1]
    assert float(printed) == float(f"{np.max(trocar.rcm_error) * 1e3:.4g}")  # [mm]: to the printed 4 digits
    tip = re.search(r"max tip error (\S+) mm", header)[1]
    assert float(tip) == float(f"{np.max(np.linalg.norm(trocar.tip - trocar.tip_ref, axis=1)) * 1e3:.4g}")
    # the suturing region in view, and large in it (the whole arm's framing made it 2 % of the view's width)
    assert np.all(np.abs(ndc[:, :3]) < 1), "the tip path leaves the view"
    span = (ndc[:, :2].max(axis=0) - ndc[:, :2].min(axis=0)) / 2  # of the view's width and height
    assert span.max() > 0.15, span
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    background = np.median(img, axis=1, keepdims=True)  # a vertical gradient: one colour per row
    assert (np.abs(img - background).sum(axis=2) > 30).sum() > 20_000  # [px]: far from blank (480 000 in all)
    assert grey_pixels(img).sum() > 10_000  # [px]: the instrument's grey wrist and jaws, close up, and the arm
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r - b > 100) & (r > g) & (g > b)).sum() > 100  # [px]: the orange actual path
    # seen from beyond the jaws (away from the arm), through the translucent wall: the wall, and the green
    # shaft line at the trocar
    assert ((r - g > 15) & (b > r - 40)).sum() > 3000  # [px]: the pink wall (the sky has r < g)
    assert ((g > b + 20) & (g > r + 40)).sum() > 10  # [px]: the green shaft line at the trocar
