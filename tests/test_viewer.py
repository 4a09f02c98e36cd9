"""The Meshcat bridge: loopback server, clear failures, replays in a real browser."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from conftest import GRASPER_XACRO, SECTION5_XACRO, screenshot, warm_pixels

import lapgrasp
from lapgrasp.cli import main
from lapgrasp.viewer import SceneWindow, Viewer
from lapgrasp.viewer_server import ViewerError, ViewerServer


@pytest.fixture(scope="module")
def fig8_short():
    return lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 8.0}).run()


@pytest.fixture(scope="module")
def arm():
    return lapgrasp.load_robot(SECTION5_XACRO)


def _listening(port: int) -> list[str]:
    """Local addresses of the sockets listening on ``port`` (from /proc/net/tcp and tcp6)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.read().splitlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hexport = local.split(":")
                if state == "0A" and int(hexport, 16) == port:
                    out.append(address)
    return out


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1].split("/")[0])


def test_server_listens_on_loopback_only():
    with ViewerServer() as server:
        for port in (_port(server.web_url), _port(server.zmq_url)):
            addresses = _listening(port)
            assert addresses, f"nothing listens on {port}"
            assert set(addresses) == {"0100007F"}, addresses  # 127.0.0.1, not 0.0.0.0 or [::]
        assert server.web_url.startswith("http://127.0.0.1:")


def test_busy_port_is_reported_and_default_port_moves_on():
    with ViewerServer() as first:
        with pytest.raises(ViewerError, match="busy"):
            ViewerServer(port=_port(first.web_url))
        with ViewerServer() as second:
            assert _port(second.web_url) != _port(first.web_url)


def test_unreachable_server_fails_within_five_seconds():
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(ViewerError, match="no viewer server answered .* within 5 s"):
        SceneWindow(f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - start < 6.0  # [s]: a bound, so a hang cannot pass


def test_a_result_for_other_joints_is_rejected(fig8_short):
    wrist = lapgrasp.load_robot(GRASPER_XACRO, joints=["wrist_pitch", "wrist_yaw"])
    with pytest.raises(ViewerError, match="result is for joints \\['joint1', 'joint2'\\]"):
        Viewer(wrist).record(fig8_short)


def test_a_20_second_replay_stays_under_5_mb(arm, tmp_path):
    result = lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 20.0}).run()
    viewer = Viewer(arm)
    frames = viewer.record(result)
    path = viewer.save_html(tmp_path / "replay.html")
    assert path.stat().st_size < 5e6  # [bytes]
    assert frames >= 200  # subsampled, not collapsed: >= 10 frames per simulated second


def test_live_play_checks_its_arguments(arm, fig8_short):
    viewer = Viewer(arm)
    with pytest.raises(ViewerError, match="needs a live viewer"):
        viewer.play(fig8_short)


def test_view_cli_bad_input(capsys, tmp_path):
    assert main(["view", "paper-fig8"]) == 2
    assert "choose --html FILE" in capsys.readouterr().err
    assert main(["view", "paper-fig99", "--html", str(tmp_path / "x.html")]) == 2
    assert "no such scenario" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.csv"), "--html", str(tmp_path / "x.html")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()


# -- in a real browser ------------------------------------------------------------


def test_exported_replay_shows_the_robot_moving_with_both_paths(chromium, tmp_path, capsys):
    html = tmp_path / "fig8.html"
    assert main(["view", "paper-fig8", "--html", str(html)]) == 0
    assert "wrote" in capsys.readouterr().out
    empty = SceneWindow()
    (tmp_path / "empty.html").write_text(empty.html())
    blank = screenshot(chromium, (tmp_path / "empty.html").as_uri(), tmp_path / "empty.png")
    early = screenshot(chromium, html.as_uri(), tmp_path / "early.png", virtual_ms=1000)
    late = screenshot(chromium, html.as_uri(), tmp_path / "late.png", virtual_ms=6000)
    assert warm_pixels(early).sum() > 200  # the orange link and the orange actual path
    assert (np.abs(early - blank).sum(axis=2) > 30).sum() > 2000  # far from an empty scene
    moved = (np.abs(early - late).sum(axis=2) > 30).sum()
    assert moved > 500, "the animation shows the same pose at 1 s and 6 s"
    desired = (np.abs(late - np.array([0x1C, 0x7E, 0xD6])).sum(axis=2) < 60).sum()
    assert desired > 20  # the blue desired path (and ghost) are drawn


def test_live_page_shows_the_robot_where_it_is_put(chromium, arm, tmp_path):
    with Viewer(arm, live=True) as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
        viewer.display(np.array([0.5, -0.8]))
        first = screenshot(chromium, viewer.url, tmp_path / "first.png")
        viewer.display(np.array([-1.0, 1.5]))
        second = screenshot(chromium, viewer.url, tmp_path / "second.png")
    assert warm_pixels(first).sum() > 100 and warm_pixels(second).sum() > 100  # the orange second link
    assert (np.abs(first - second).sum(axis=2) > 30).sum() > 500  # it moved


def test_grasper_replay_shows_the_instrument(chromium, tmp_path):
    result = lapgrasp.load_scenario("grasper-tremor").with_changes(top={"duration": 1.0}).run()
    viewer = Viewer(result.robot)
    viewer.record(result)
    path = viewer.save_html(tmp_path / "grasper.html")
    img = screenshot(chromium, path.as_uri(), tmp_path / "grasper.png")
    assert warm_pixels(img).sum() > 100  # the gold jaws


def test_jupyter_cell_embeds_the_scene(arm, fig8_short):
    viewer = Viewer(arm)
    viewer.record(fig8_short, fps=5)
    cell = viewer.jupyter_cell().data
    assert cell.startswith("<div") and "srcdoc=" in cell and "MeshCat.Viewer" in cell
    assert viewer._repr_html_() == cell


def test_viewer_cli_reports_a_busy_port(capsys):
    with ViewerServer() as server:
        assert main(["viewer", "--port", str(_port(server.web_url))]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and "busy" in errors[0]  # meshcat may also say which ports it tried


def test_saved_result_round_trips_for_the_viewer(tmp_path, capsys):
    assert main(["simulate", "grasper-tremor", "--out", str(tmp_path)]) == 0
    from lapgrasp.results import SimulationResult

    back = SimulationResult.from_csv(tmp_path / "grasper-tremor.csv")
    fresh = lapgrasp.load_scenario("grasper-tremor").run()
    np.testing.assert_array_equal(back.q, fresh.q)
    np.testing.assert_array_equal(back.tip, fresh.tip)
    assert back.joint_names == ["wrist_pitch", "wrist_yaw"]


def test_mesh_robots_replay_with_enough_frames_and_a_size_warning():
    result = lapgrasp.load_scenario("ur5-tremor").with_changes(top={"duration": 2.0}).run()
    viewer = Viewer(result.robot)
    with pytest.warns(UserWarning, match="the scene alone takes .* MB \\(meshes\\)"):
        frames = viewer.record(result, ghost=False, arrows=False)
    assert frames >= 20  # 10 per simulated second at the least


def test_live_play_paces_the_run_and_leaves_the_last_pose(arm, fig8_short):
    import umsgpack
    from meshcat.servers.tree import find_node

    short = lapgrasp.load_scenario("paper-fig8").with_changes(top={"duration": 1.0}).run()
    with Viewer(arm, live=True) as viewer:
        start = time.monotonic()
        viewer.play(short, speed=2.0, fps=20)
        elapsed = time.monotonic() - start
        last = viewer._frames(short, 20)[-1]
        node, expected = viewer._placements("robot", short.q[last])[-1]
        path = ["meshcat"] + [p for p in node.split("/") if p]  # the viewer draws under /meshcat
        sent = umsgpack.unpackb(find_node(viewer.window.tree, path).transform)
    assert elapsed >= 0.95 * short.t[last] / 2.0  # [s]: paced at twice real time, not dumped at once
    np.testing.assert_allclose(np.array(sent["matrix"]).reshape(4, 4).T, expected, atol=1e-6)
