"""The Meshcat bridge: loopback server, clear failures, replays in a real browser."""

from __future__ import annotations

import socket
import threading
import time
import urllib.request
from html.parser import HTMLParser

import numpy as np
import pytest
from conftest import GRASPER_XACRO, SECTION5_XACRO, screenshot, warm_pixels

import lapgrasp
from lapgrasp.cli import main
from lapgrasp.viewer import SceneWindow, Viewer
from lapgrasp.viewer import server as viewer_server
from lapgrasp.viewer.server import ViewerError, ViewerServer, check_address, check_zmq_url, exposure_warning


def grey_pixels(img):
    """Mask of the robot's neutral greys (r, g and b within 12 of each other, not black), below meshcat's
    "Open Controls" bar; never the sky's blue gradient."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mask = (np.abs(r - g) < 12) & (np.abs(g - b) < 12) & (np.abs(r - b) < 12) & (r > 40)
    mask[:30] = False
    return mask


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
        web, zmq_port = _port(first.web_url), _port(first.zmq_url)
        with pytest.raises(ViewerError, match=rf"^web port {web} \(`port`\) is busy on 127.0.0.1: choose another "
                                              "`port`, or omit it"):
            ViewerServer(port=web)
        with pytest.raises(ViewerError, match=rf"^ZeroMQ port {zmq_port} \(`zmq_port`\) is busy on 127.0.0.1"):
            ViewerServer(zmq_port=zmq_port)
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


# -- what the server is sent, and where it listens ----------------------------------


def _garbage_requests() -> list[list[bytes]]:
    """Malformed requests, each of which meshcat's own handler leaves unanswered or forwards to the page."""
    import umsgpack

    box = {"type": "set_object", "path": "/meshcat/box", "object": {"object": {"type": "Mesh"}}}
    deep: object = 1
    for _ in range(100):
        deep = [deep]
    return [
        [b"set_object"],  # wrong number of frames
        [b"url", b"extra"],
        [b"no_such_command"],  # unknown command
        [b"\xff\xfe\x00garbage"],  # a command that is not text
        [b"set_object", b"/meshcat/box", b"\xc1\xc1\xc1"],  # not MessagePack
        [b"set_object", b"/meshcat/box", umsgpack.packb(box)[:-3]],  # truncated
        [b"set_object", b"/meshcat/box", umsgpack.packb(box) + b"junk"],  # trailing bytes
        [b"set_object", b"/meshcat/box", umsgpack.packb(deep)],  # nested past any scene
        [b"set_object", b"/meshcat/box", umsgpack.packb([1, 2, 3])],  # not a map
        [b"set_object", b"/meshcat/box", umsgpack.packb(dict(box, object="not an object"))],
        [b"set_object", b"/meshcat/other", umsgpack.packb(box)],  # the payload's path is not the frame's
        [b"set_object", b"\xff\xfe", umsgpack.packb(box)],  # a path that is not UTF-8
        # the page acts on the payload's own type, and set_control eval()s its callback
        [b"set_property", b"/meshcat/box", umsgpack.packb({"type": "set_control", "path": "/meshcat/box",
                                                            "name": "x", "callback": "alert(1)"})],
        [b"set_transform", b"/meshcat/box", umsgpack.packb({"type": "set_transform", "path": "/meshcat/box",
                                                            "matrix": [1.0, 2.0]})],
        [b"set_animation", b"", umsgpack.packb({"type": "set_animation", "path": "", "animations": "x"})],
    ]


def test_malformed_requests_get_an_error_and_the_server_keeps_serving():
    import meshcat
    import meshcat.geometry as mg
    import zmq
    from meshcat.visualizer import ViewerWindow

    bad = _garbage_requests()
    with ViewerServer(browser_timeout=0.5) as server:
        req = zmq.Context.instance().socket(zmq.REQ)
        req.setsockopt(zmq.RCVTIMEO, 5000)  # [ms]: a server that stopped answering fails the test, never hangs it
        req.setsockopt(zmq.SNDTIMEO, 5000)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(server.zmq_url)
        try:
            for frames in bad:
                req.send_multipart(frames)
                reply = req.recv()
                assert reply.startswith(b"error: ") and b"\n" not in reply, (frames[0], reply)
            for frames in ([b"wait"], [b"capture_image", b"", b""]):  # no browser: an error after 0.5 s, not a hang
                start = time.monotonic()
                req.send_multipart(frames)
                assert req.recv().startswith(b"error: no browser")
                assert time.monotonic() - start < 3.0
            with socket.create_connection(("127.0.0.1", _port(server.zmq_url)), timeout=5) as raw:
                raw.sendall(b"GET / HTTP/1.1\r\n\r\n" + bytes(range(256)))  # not even ZeroMQ

            # a plain meshcat client still draws, and the page still loads
            context = ViewerWindow.context
            context.setsockopt(zmq.RCVTIMEO, 5000)  # defaults for the sockets meshcat makes from here
            context.setsockopt(zmq.LINGER, 0)
            try:
                vis = meshcat.Visualizer(zmq_url=server.zmq_url)
                vis["box"].set_object(mg.Box([0.1, 0.2, 0.3]))
                vis["box"].set_transform(np.eye(4))
                vis.window.zmq_socket.close(linger=0)
            finally:
                context.setsockopt(zmq.RCVTIMEO, -1)
                context.setsockopt(zmq.LINGER, -1)
            req.send(b"get_scene")
            scene = req.recv().decode()
            assert scene.count("data:application/octet-binary;base64,") == 2  # the box and its pose, nothing bad
            with urllib.request.urlopen(server.web_url, timeout=5) as page:
                assert page.status == 200 and b"main.min.js" in page.read()

            # lapgrasp's own client says what the server refused
            class Malformed:
                def lower(self):
                    return {"type": "set_object", "path": "/meshcat/x", "object": 3}

            window = SceneWindow(server.zmq_url)
            with pytest.raises(ViewerError, match="refused set_object '/meshcat/x': error: set_object .*: the "
                                                  "payload is malformed"):
                window.send(Malformed())
            window.close()
            assert server.process.poll() is None
        finally:
            req.close(linger=0)
    refused = [line for line in server.log if "refused a request" in line]
    assert len(refused) == len(bad) + 1, refused  # each named, on one line


def test_a_host_off_loopback_warns_that_the_command_socket_is_open():
    for host, addresses in (("127.0.0.1", ()), ("127.3.2.1", ()), ("::1", ()), ("localhost", ()),
                            ("LOCALHOST.", ()), ("myhost", ["127.0.1.1"])):
        assert exposure_warning(host, addresses) is None, host
    for host, addresses in (("0.0.0.0", ()), ("::", ()), ("192.168.1.20", ()), ("10.0.0.2", ["10.0.0.2"]),
                            ("myhost", ()), ("myhost", ["127.0.1.1", "10.0.0.2"])):
        warning = exposure_warning(host, addresses)
        assert warning is not None and "\n" not in warning, host
        assert f"`host` {host} " in warning and "unauthenticated" in warning
        assert "can drive the viewer" in warning and "web page is exposed" in warning
    assert "every interface" in exposure_warning("0.0.0.0")


class _Bridge:
    """Stands in for a bridge, so serve() can be run without binding anything."""

    zmq_url, web_url = "tcp://10.1.2.3:6000", "http://10.1.2.3:7000/static/"

    def __init__(self, host):
        self.addresses = [host]

    def run(self):
        raise KeyboardInterrupt


def test_serve_warns_once_off_loopback_and_never_on_it(monkeypatch, capsys):
    monkeypatch.setattr(viewer_server, "make_bridge", lambda host, *args: _Bridge(host))
    assert viewer_server.serve(["--host", "10.1.2.3"]) == 0
    out = capsys.readouterr()
    warnings_ = [line for line in out.err.splitlines() if line]
    assert len(warnings_) == 1 and warnings_[0].startswith("lapgrasp viewer: warning: --host 10.1.2.3 ")
    assert "unauthenticated" in warnings_[0] and "zmq_url=tcp://10.1.2.3:6000" in out.out
    assert viewer_server.serve(["--host", "127.0.0.1"]) == 0
    assert capsys.readouterr().err == ""


def test_port_zero_takes_a_free_port_and_loopback_prints_no_warning(recwarn):
    with ViewerServer(port=0, zmq_port=0) as server:
        assert _port(server.web_url) >= 7000 and _port(server.zmq_url) >= 6000
    assert not [line for line in server.log if "warning" in line.lower()]
    assert not [w for w in recwarn if "unauthenticated" in str(w.message)]


@pytest.mark.parametrize("kwargs, message", [
    ({"port": -1}, r"^web port -1 \(`port`\) is out of range: choose 1-65535, or 0 or nothing to take the first "
                   r"free port from 7000$"),
    ({"port": 65536}, r"^web port 65536 \(`port`\) is out of range"),
    ({"zmq_port": 70000}, r"^ZeroMQ port 70000 \(`zmq_port`\) is out of range: .* from 6000$"),
    ({"port": 7005, "zmq_port": 7005}, r"^`port` and `zmq_port` are both 7005"),
    ({"host": ""}, r"^`host` '' is empty, which would listen on every interface"),
    ({"host": "192.0.2.1"}, r"^`host` 192.0.2.1 is not an address of this machine \(.*\): give one of its "
                            r"addresses .*, or omit `host` for 127.0.0.1$"),  # TEST-NET-1: never local
])
def test_bad_addresses_are_refused_before_anything_starts(kwargs, message, capsys):
    with pytest.raises(ViewerError, match=message):
        check_address(**{"host": "127.0.0.1", **kwargs})
    start = time.monotonic()
    with pytest.raises(ViewerError, match=message):
        ViewerServer(**kwargs)
    assert time.monotonic() - start < 1.0  # [s]: refused in this process, no server started
    argv = [a for k, v in kwargs.items() for a in (f"--{k.replace('_', '-')}", str(v))]
    assert viewer_server.serve(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("lapgrasp viewer: error: ")  # no port search, no traceback


def test_the_server_process_reports_what_it_refused(monkeypatch):
    with ViewerServer() as first:
        # skip this process's own check: the subprocess's message must come back as the error
        monkeypatch.setattr(viewer_server, "check_address", lambda *args: ["127.0.0.1"])
        with pytest.raises(ViewerError, match=rf"^web port {_port(first.web_url)} \(`port`\) is busy"):
            ViewerServer(port=_port(first.web_url))


def test_an_ipv6_loopback_server_is_reachable():
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback here")
    with ViewerServer(host="::1") as server:
        assert server.zmq_url.startswith("tcp://[::1]:") and server.web_url.startswith("http://[::1]:")
        listening = set(_listening(_port(server.web_url)))  # another server may hold the port on 127.0.0.1
        assert "00000000000000000000000001000000" in listening  # ::1
        assert not listening & {"00000000", "00000000000000000000000000000000"}  # never 0.0.0.0 or [::]
        window = SceneWindow(server.zmq_url)
        assert window.web_url == server.web_url
        window.close()
        with urllib.request.urlopen(server.web_url, timeout=5) as page:
            assert page.status == 200


@pytest.mark.parametrize("url", ["127.0.0.1:6000", "http://127.0.0.1:6000", "tcp://127.0.0.1", "tcp://127.0.0.1:",
                                 "tcp://127.0.0.1:abc", "tcp://127.0.0.1:0", "tcp://127.0.0.1:65536",
                                 "tcp://*:6000", "tcp://:6000", "ipc:///tmp/viewer", "tcp://a b:6000",
                                 "tcp://[::1:6000", "tcp://[nope]:6000", "tcp://127.0.0.1:6000/x",
                                 "tcp://127.0.0.1:6000\n", ""])
def test_zmq_urls_that_are_not_tcp_host_port_are_refused(url):
    start = time.monotonic()
    with pytest.raises(ViewerError, match=r"^zmq_url .* is not a ZeroMQ address of the form tcp://HOST:PORT") as e:
        SceneWindow(url)
    assert "\n" not in str(e.value) and time.monotonic() - start < 1.0


def test_well_formed_zmq_urls_pass():
    for url in ("tcp://127.0.0.1:6000", "tcp://localhost:1", "tcp://[::1]:65535", "tcp://viewer-host.lan:6001"):
        assert check_zmq_url(url) == url


def test_an_empty_zmq_url_is_refused_not_taken_for_offline(arm):
    with pytest.raises(ViewerError, match="tcp://HOST:PORT"):
        Viewer(arm, zmq_url="")


def test_a_server_that_answers_no_web_address_is_refused():
    import zmq

    rep = zmq.Context.instance().socket(zmq.REP)
    rep.setsockopt(zmq.LINGER, 0)
    rep.setsockopt(zmq.RCVTIMEO, 5000)
    port = rep.bind_to_random_port("tcp://127.0.0.1")

    def answer():
        try:
            rep.recv()
            rep.send(b'"><script>alert(1)</script>')
        except zmq.Again:
            pass

    thread = threading.Thread(target=answer)
    thread.start()
    try:
        with pytest.raises(ViewerError, match="answered the URL request with .*, not a web address"):
            SceneWindow(f"tcp://127.0.0.1:{port}")
    finally:
        thread.join(6)
        rep.close(linger=0)


class _Tags(HTMLParser):
    def __init__(self, text):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_urls_placed_in_html_are_escaped(arm):
    viewer = Viewer(arm)
    url = 'http://127.0.0.1:7000/static/"><script>alert(1)</script>'
    viewer.window.web_url = url  # what a hostile server could answer
    cell = viewer.jupyter_cell().data
    assert "<script>" not in cell and "&quot;&gt;&lt;script&gt;" in cell
    tags = _Tags(cell).tags
    assert [t for t, _ in tags] == ["div", "iframe"] and tags[1][1]["src"] == url  # one attribute, the whole URL
    viewer.window.web_url = None
    tags = _Tags(viewer.jupyter_cell().data).tags  # offline: the page itself, in srcdoc
    assert [t for t, _ in tags] == ["div", "iframe"] and "MeshCat.Viewer" in tags[1][1]["srcdoc"]


# -- in a real browser ------------------------------------------------------------


def test_exported_replay_shows_the_robot_moving_with_both_paths(chromium, tmp_path, capsys):
    html = tmp_path / "fig8.html"
    assert main(["view", "paper-fig8", "--html", str(html)]) == 0
    assert "wrote" in capsys.readouterr().out
    empty = SceneWindow()
    (tmp_path / "empty.html").write_text(empty.html())
    blank = screenshot(chromium, (tmp_path / "empty.html").as_uri(), tmp_path / "empty.png")
    # the scene alone (#bare hides the page's heading, legend and controls, whose marks have the paths' colours)
    early = screenshot(chromium, html.as_uri() + "#bare", tmp_path / "early.png", virtual_ms=1000)
    late = screenshot(chromium, html.as_uri() + "#bare", tmp_path / "late.png", virtual_ms=6000)
    assert warm_pixels(early).sum() > 200  # the orange actual path
    assert grey_pixels(early).sum() > 300  # the grey links: no link takes a path's colour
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
    assert grey_pixels(first).sum() > 100 and grey_pixels(second).sum() > 100  # the grey links
    assert (np.abs(first - second).sum(axis=2) > 30).sum() > 500  # it moved


def test_grasper_replay_shows_the_instrument(chromium, tmp_path):
    result = lapgrasp.load_scenario("grasper-tremor").with_changes(top={"duration": 1.0}).run()
    viewer = Viewer(result.robot)
    viewer.record(result)
    path = viewer.save_html(tmp_path / "grasper.html")
    img = screenshot(chromium, path.as_uri() + "#bare", tmp_path / "grasper.png")  # the scene alone
    assert grey_pixels(img).sum() > 5000  # the grey wrist and jaws, close up
    assert warm_pixels(img).sum() > 50  # the orange actual path, clear of the instrument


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
    every = fresh.record_every()  # the file's rows are every few steps (a scenario's record rate)
    np.testing.assert_array_equal(back.q, fresh.q[::every])
    np.testing.assert_array_equal(back.tip, fresh.tip[::every])
    assert back.joint_names == ["wrist_pitch", "wrist_yaw"]


def test_mesh_robots_replay_with_enough_frames_and_a_size_warning(recwarn):
    result = lapgrasp.load_scenario("ur5-tremor").with_changes(top={"duration": 2.0}).run()
    viewer = Viewer(result.robot, geometry="visual")  # its visual meshes, whatever the page's size
    with pytest.warns(UserWarning, match="the scene alone takes .* MB \\(meshes\\): .* geometry='collision'"):
        frames = viewer.record(result, ghost=False, arrows=False)
    assert frames >= 20  # 10 per simulated second at the least
    assert viewer.simplified == []
    recwarn.clear()
    auto = Viewer(result.robot)  # geometry="auto": the large visual meshes give way to the collision ones
    frames = auto.record(result, ghost=False, arrows=False)
    assert not [w for w in recwarn if "the scene alone takes" in str(w.message)]
    assert len(auto.to_html()) < 4.5e6 and frames >= 20  # [bytes]: HTML_BUDGET; [frames]: 10 per second
    assert "shoulder_link" in auto.simplified and "collision meshes for" in auto.window.title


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


def test_the_command_line_names_its_flags_where_the_library_names_its_arguments(capsys):
    from lapgrasp._io import command_line

    assert command_line("`port` and `zmq_port` are both 7005; see `ip addr`") == \
        "--port and --zmq-port are both 7005; see `ip addr`"
    with pytest.raises(ViewerError, match=r"^`port` and `zmq_port` are both 7005"):
        check_address("127.0.0.1", 7005, 7005)
    assert main(["viewer", "--port", "7005", "--zmq-port", "7005"]) == 2
    err = capsys.readouterr().err
    assert "--port and --zmq-port are both 7005" in err and "`" not in err


# -- the camera and the arrows' scale ----------------------------------------------------


def test_the_camera_looks_along_the_tip_path_s_normal_unless_it_is_not_planar():
    from lapgrasp.viewer.camera import PLANAR_BELOW, path_normal, tipped

    rng = np.random.default_rng(0)
    u = np.linspace(0, 2 * np.pi, 200)
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    loop = np.outer(np.cos(u), e1) + np.outer(np.sin(2 * u), e2)  # a figure eight in the plane normal to n
    toward = np.array([0.35, -0.92, 0.15])
    noisy = loop + 0.01 * rng.standard_normal(loop.shape)
    normal = path_normal(noisy, toward)
    assert abs(normal @ n) > 0.999 and normal @ toward >= 0  # the SVD's normal, on the default view's side
    assert path_normal(noisy, toward, away=n) @ n < -0.999  # away from the robot when it is off the plane
    helix = np.c_[np.cos(u), np.sin(u), 0.5 * u]  # not planar: smallest singular value far over 10 %
    assert path_normal(helix, toward) is None
    flat = np.c_[np.cos(u), np.sin(u), (PLANAR_BELOW / 2) * np.cos(3 * u)]
    assert abs(path_normal(flat, toward) @ [0, 0, 1]) > 0.99
    line = np.outer(u, [1.0, 0.0, 0.0])  # in every plane through it: the normal nearest the default view
    normal = path_normal(line, toward)
    assert abs(normal @ [1, 0, 0]) < 1e-12 and normal @ toward > 0.9
    assert path_normal(np.zeros((10, 3)), toward) is None  # no motion
    up = tipped(np.array([0.0, 0.0, 1.0]), toward / np.linalg.norm(toward))  # tipped 20 degrees, not straight down
    assert np.degrees(np.arccos(up[2])) == pytest.approx(20.0)


@pytest.mark.parametrize("scenario", ["paper-fig8", "grasper-tremor"])
def test_the_camera_faces_the_planar_tip_paths(scenario):
    from lapgrasp.viewer.camera import VIEW_TILT, framing, tip_points

    result = lapgrasp.load_scenario(scenario).with_changes(top={"duration": 3.0}).run()
    points = tip_points(result)
    normal = np.linalg.svd(points - points.mean(axis=0))[2][2]
    view = framing(result.robot, result)
    assert abs(view.direction @ normal) == pytest.approx(np.cos(VIEW_TILT))  # 20 degrees off the normal
    side = np.array([0.35, -0.92, 0.15]) / np.linalg.norm([0.35, -0.92, 0.15])  # the old view: 63 deg for the wrist
    assert np.degrees(np.arccos(abs(side @ normal))) > (60 if scenario == "grasper-tremor" else 20)


@pytest.mark.parametrize("scenario", ["paper-fig8", "grasper-tremor"])
def test_the_peak_arrow_is_a_fifth_of_the_robot_s_reach(scenario):
    from lapgrasp.viewer.scene import arrow_size, robot_reach

    result = lapgrasp.load_scenario(scenario).with_changes(top={"duration": 1.0}).run()
    scale, radius = arrow_size(result.robot, [result])
    reach = robot_reach(result.robot, result)
    peak = float(np.max(np.abs(result.disturbance))) * scale + 4 * radius  # the shaft and its head
    assert 0.1 * reach <= peak <= 0.3 * reach, (peak, reach)
    if scenario == "paper-fig8":
        assert reach == pytest.approx(2.0)  # [m]: two 1 m links (the arrow was 88.7 cm, as long as one)
