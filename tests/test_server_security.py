"""The browser servers against pages of other sites: what such a page can send is refused, a page of the server works.

Any web page the user opens can make the browser send requests to a server on this machine: a page GET
(an ``<img>``, a form, ``fetch``), a websocket handshake (it carries the page's ``Origin``), and, through
a name of the attacker's rebound to 127.0.0.1 (DNS rebinding), requests whose ``Host`` and ``Origin`` are
that name. Each test sends those shapes first, as a page would, and checks that they are refused, then
that the server's own page still works. Every server is started here, on 127.0.0.1 and a free port, and
stopped here.
"""

from __future__ import annotations

import asyncio
import queue
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from lapgrasp.cli import main
from lapgrasp.tuning import DEFAULT_MAX_SESSIONS, TuneError, application, websocket_origins
from lapgrasp.viewer.server import ViewerServer, foreign_request, own_names

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from tune_latency import open_page  # noqa: E402

EVIL = "evil.example"
#: Page loads of the attack (20 sessions cost 440 MB and 20 s of the server's loop before).
LOADS = 20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss(pid: int) -> float:
    """The resident memory [MB] of process ``pid``."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for process {pid}")


def _get(url: str, headers: dict[str, str]) -> tuple[int, str]:
    """Status and body of a GET with these headers."""
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers), timeout=30) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def _handshake(url: str, headers: dict[str, str], subprotocols: list[str] | None = None) -> int:
    """101 if a websocket handshake with these headers opens (it is closed at once), else its HTTP status."""
    from tornado.httpclient import HTTPClientError, HTTPRequest
    from tornado.websocket import websocket_connect

    async def connect() -> int:
        try:
            ws = await asyncio.wait_for(websocket_connect(HTTPRequest(url, headers=headers),
                                                          subprotocols=subprotocols), 20)
        except HTTPClientError as e:
            return e.code
        ws.close()
        return 101

    with ThreadPoolExecutor(1) as pool:  # its own event loop: Playwright's runs in this thread
        return pool.submit(asyncio.run, connect()).result(timeout=30)


class _Tune:
    """``lapgrasp tune paper-fig7`` in a subprocess on a free port, with ``args``; :meth:`stop` ends it."""

    def __init__(self, save_dir: Path, *args: str, timeout: float = 180.0) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.proc = subprocess.Popen([sys.executable, "-m", "lapgrasp", "tune", "paper-fig7", "--port",
                                      str(self.port), "--save-dir", str(save_dir), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(line) for line in self.proc.stdout or ()],
                         daemon=True).start()  # read all it prints, so a full pipe never blocks it
        seen, deadline = [], time.monotonic() + timeout
        while not any("http://" in line for line in seen):
            try:
                seen.append(self.lines.get(timeout=max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                self.stop()
                raise AssertionError(f"lapgrasp tune printed no URL within {timeout:g} s: {''.join(seen)}") from None

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def tune(tmp_path_factory) -> Iterator[_Tune]:
    """A tuning server that holds one tab's session at most."""
    server = _Tune(tmp_path_factory.mktemp("tuned"), "--max-sessions", "1")
    yield server
    server.stop()


def _token(page: str) -> str:
    """The session token of a Bokeh page, which its websocket presents."""
    m = re.search(r'"token"\s*:\s*"([^"]+)"', page)
    assert m, "the page has no session token"
    return m.group(1)


# -- lapgrasp tune ------------------------------------------------------------------


def test_foreign_page_loads_build_no_session(tune):
    port = tune.port
    shapes = [  # what another site's page makes the browser send, and what the server answers
        ({"Origin": f"http://{EVIL}"}, 403),  # fetch() from its page
        ({"Origin": f"http://{EVIL}:{port}", "Host": f"{EVIL}:{port}"}, 403),  # its name, rebound to 127.0.0.1
        ({"Host": f"{EVIL}:{port}"}, 403),  # the same, navigated
        ({"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Dest": "iframe"}, 200),  # an <iframe> or <img>: the page
    ]
    before = _rss(tune.proc.pid)
    slowest = 0.0
    for i in range(LOADS):
        headers, expected = shapes[i % len(shapes)]
        start = time.monotonic()
        status, page = _get(tune.url, headers)
        slowest = max(slowest, time.monotonic() - start)
        assert status == expected, (headers, status, page)
        if status == 403:
            assert page.count("\n") == 1 and "refused" in page and "is not this server's" in page, page
        else:
            assert _token(page)  # Bokeh's page, whose document would come over its websocket
    grown = _rss(tune.proc.pid) - before
    # a session is a scenario and its run, about 22 MB: 20 of them grew it by 440 MB and took ~1 s each
    assert grown < 40, f"{LOADS} page loads grew the server by {grown:.0f} MB"
    assert slowest < 5.0, f"a page load took {slowest:.1f} s: it simulated"


def test_a_websocket_from_another_origin_is_refused_and_one_from_the_server_opens(tune):
    port, ws = tune.port, f"ws://127.0.0.1:{tune.port}/ws"
    before = _rss(tune.proc.pid)
    for headers in ({"Origin": f"http://{EVIL}"}, {"Origin": f"http://{EVIL}:{port}", "Host": f"{EVIL}:{port}"},
                    {"Origin": "null"}, {"Origin": f"http://127.0.0.1:{port + 1}"}):
        token = _token(_get(tune.url, {})[1])
        assert _handshake(ws, headers, ["bokeh", token]) == 403, headers
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}"):  # the page of the server itself
        token = _token(_get(tune.url, {})[1])
        assert _handshake(ws, {"Origin": origin}, ["bokeh", token]) == 101, origin
    assert _rss(tune.proc.pid) - before < 40  # an open websocket alone builds no session either


def test_the_servers_own_page_tunes_and_a_tab_past_the_limit_says_so(browser, tune):
    first = open_page(browser, tune.url)  # the legitimate page: its session is built once it connects
    assert "lapgrasp tune: paper-fig7" in first.inner_text("h2")
    second = browser.new_page()
    second.goto(tune.url)
    second.wait_for_selector(".session-limit", timeout=60000)
    line = second.inner_text(".session-limit")
    assert "holds 1 tuning page, its limit" in line and "--max-sessions" in line and "\n" not in line.strip()
    assert second.evaluate("() => Bokeh.documents[0].get_model_by_name('readout') === null")
    first.close()  # its place is free once the server drops the session (15 s unused, checked every 5 s)
    second.wait_for_function("() => Bokeh.documents[0].get_model_by_name('readout') !== null",
                             timeout=90000)  # and the waiting tab takes it by itself
    assert "lapgrasp tune: paper-fig7" in second.inner_text("h2")
    second.close()


def test_the_allowed_origins_are_the_servers_own_names_never_a_wildcard():
    port = 5006
    assert websocket_origins("127.0.0.1", port) == [f"127.0.0.1:{port}", f"localhost:{port}"]
    everywhere = websocket_origins("0.0.0.0", port)
    assert not any("*" in o for o in everywhere), everywhere
    assert all(o.endswith(f":{port}") for o in everywhere)
    assert {f"127.0.0.1:{port}", f"localhost:{port}", f"{socket.gethostname().lower()}:{port}",
            f"{socket.getfqdn().lower()}:{port}"} <= set(everywhere)
    assert not any(EVIL in o for o in everywhere)


def test_every_interface_refuses_another_origin_and_takes_the_machines_name(tmp_path):
    server = _Tune(tmp_path, "--host", "0.0.0.0")
    try:
        port, ws = server.port, f"ws://127.0.0.1:{server.port}/ws"
        for origin in (f"http://{EVIL}:{port}", f"http://{EVIL}"):  # `*:PORT` let the first in
            token = _token(_get(server.url, {})[1])
            assert _handshake(ws, {"Origin": origin}, ["bokeh", token]) == 403, origin
        assert _get(server.url, {"Host": f"{EVIL}:{port}"})[0] == 403
        for name in ("127.0.0.1", "localhost", socket.gethostname(), "0.0.0.0"):  # 0.0.0.0: the URL it prints
            status, page = _get(server.url, {"Host": f"{name}:{port}"})
            assert status == 200, name
            own = {"Host": f"{name}:{port}", "Origin": f"http://{name}:{port}"}
            assert _handshake(ws, own, ["bokeh", _token(page)]) == 101, name
    finally:
        server.stop()


def test_the_session_limit_is_checked_before_anything_starts(capsys):
    assert DEFAULT_MAX_SESSIONS == 8
    for bad in (0, -1, 1.5, True):
        with pytest.raises(TuneError, match="`max_sessions` must be a whole number >= 1"):
            application("paper-fig7", max_sessions=bad)
    assert main(["tune", "paper-fig7", "--max-sessions", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--max-sessions must be >= 1, got 0" in err


# -- the Meshcat viewer server --------------------------------------------------------


def test_the_viewer_refuses_a_foreign_host_or_origin_and_serves_its_own_page():
    with ViewerServer() as server:
        port = int(re.fullmatch(r"http://127\.0\.0\.1:(\d+)/static/", server.web_url)[1])
        page, ws = server.web_url, f"ws://127.0.0.1:{port}/"
        rebound = {"Host": f"{EVIL}:{port}", "Origin": f"http://{EVIL}:{port}"}  # DNS rebinding's handshake
        assert _handshake(ws, rebound) == 403  # was accepted: meshcat's check compared Origin with Host
        for headers in ({"Origin": f"http://{EVIL}:{port}"}, {"Host": f"{EVIL}:{port}"}, {"Origin": "null"},
                        {"Origin": f"file://127.0.0.1:{port}"}, {"Host": f"127.0.0.1:{port + 1}"}):
            assert _handshake(ws, headers) == 403, headers
        for headers in (rebound, {"Host": f"{EVIL}:{port}"}, {"Origin": f"http://{EVIL}"}):
            status, body = _get(page, headers)
            assert status == 403 and "refused" in body and body.count("\n") == 1, (headers, status, body)
        # its own page, by either loopback name, and its websocket from that page
        for name in ("127.0.0.1", "localhost"):
            status, body = _get(page, {"Host": f"{name}:{port}"})
            assert status == 200 and "<html" in body.lower()
            assert _handshake(ws, {"Host": f"{name}:{port}", "Origin": f"http://{name}:{port}"}) == 101
        assert _handshake(ws, {}) == 101  # a client that sends no Origin (not a browser page)
        deadline = time.monotonic() + 5
        while not any(f"'{EVIL}:{port}'" in line for line in server.log) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any("refused a request" in line and EVIL in line for line in server.log), list(server.log)


def test_own_names_and_the_request_check():
    assert own_names("127.0.0.1", 7000) == ["127.0.0.1:7000", "localhost:7000"]
    assert set(own_names("::1", 7000)) == {"[::1]:7000", "127.0.0.1:7000", "localhost:7000"}
    names = set(own_names("127.0.0.1", 7000))
    assert foreign_request({"Host": "127.0.0.1:7000", "Origin": "http://localhost:7000"}, names) is None
    assert foreign_request({"Host": "LOCALHOST:7000"}, names) is None  # names ignore case
    for headers, needle in (({}, "Host ''"), ({"Host": "evil.example:7000"}, "Host 'evil.example:7000'"),
                            ({"Host": "127.0.0.1:7000", "Origin": "null"}, "Origin 'null'"),
                            ({"Host": "127.0.0.1:7000", "Sec-WebSocket-Origin": "http://evil.example:7000"},
                             "Sec-WebSocket-Origin")):
        why = foreign_request(headers, names)
        assert why is not None and needle in why, (headers, why)
