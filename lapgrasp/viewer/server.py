"""A Meshcat server that listens where it says it does, and survives what it is sent.

meshcat 0.3.2's ``meshcat-server`` prints ``127.0.0.1`` but its web server
listens on every interface (tornado's ``listen(port)`` binds ``0.0.0.0`` and
``[::]``), which exposes the viewer to the network. :class:`LoopbackBridge`
is meshcat's own bridge with its web server bound to ``host`` (127.0.0.1 by
default); its ZeroMQ socket already binds ``host``.

The ZeroMQ socket takes commands from anyone who can reach it: there is no
authentication (``lapgrasp viewer`` warns when ``--host`` is not a loopback
address). meshcat's own handler leaves its REQ/REP socket waiting for an
answer that never comes when a request is malformed, so one bad request
stopped the server for every client, and it forwards payloads to the browsers
unchecked (the page acts on the payload's own ``type``, ``set_control``'s
``eval`` included). :class:`LoopbackBridge` answers every request exactly once,
an error for a malformed one, and forwards only payloads that are the command
they claim to be (:func:`check_command`).

Its web server answers only its own pages: a request (the websocket's
handshake included) whose ``Host``, or ``Origin`` when it has one, is not one
of the server's own names (:func:`own_names`) gets 403. meshcat's websocket
took any ``Origin`` that named the ``Host`` it was sent to, which is what a
page of another site's name rebound to 127.0.0.1 sends (DNS rebinding).

Run it with ``lapgrasp viewer`` or ``python -m lapgrasp.viewer``; from
Python, :class:`ViewerServer` starts one in a subprocess and stops it.
"""

from __future__ import annotations

import argparse
import collections
import errno
import functools
import io
import ipaddress
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
import warnings
from collections.abc import Collection, Sequence
from typing import TYPE_CHECKING, Any

from .._io import command_line, library_words
from ..exceptions import ViewerError

DEFAULT_HOST = "127.0.0.1"
#: Where the search for a free port starts when none is given (meshcat's defaults).
DEFAULT_WEB_PORT, DEFAULT_ZMQ_PORT = 7000, 6000
#: Seconds a ``wait`` or ``capture_image`` request waits for a browser before it is answered with an error.
#: Until it is answered the REQ/REP socket serves no one else, so this is kept short.
BROWSER_TIMEOUT = 10.0
#: Deepest nesting of arrays and maps accepted in a command's payload (a recorded animation nests 9 deep).
MAX_DEPTH = 32
#: Frames of each request the server answers.
FRAMES = {"url": 1, "wait": 1, "get_scene": 1, "capture_image": 3, "set_transform": 3, "set_object": 3,
          "delete": 3, "set_property": 3, "set_animation": 3}
ZMQ_URL_FORM = "tcp://HOST:PORT"
_ERROR_PREFIX = "lapgrasp viewer: error: "


# -- addresses -------------------------------------------------------------------


def _ipv6(host: str) -> bool:
    try:
        ipaddress.IPv6Address(host)
    except ValueError:
        return False
    return True


def zmq_url(host: str, port: int) -> str:
    """The ZeroMQ address of ``host``:``port`` (an IPv6 address in brackets).

    Args:
        host: An address or a host name.
        port: The port.
    """
    return f"tcp://[{host}]:{port}" if _ipv6(host) else f"tcp://{host}:{port}"


def check_zmq_url(url: str) -> str:
    """``url`` if it is a ZeroMQ address ``tcp://HOST:PORT`` a client can connect to.

    Args:
        url: The address to check.

    Raises:
        ViewerError: another form (``ipc://``, no port, a port out of 1-65535, a wildcard host).
    """
    m = re.fullmatch(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):([0-9]{1,5})",
                     url) if isinstance(url, str) else None
    if m is None or not 1 <= int(m.group(2)) <= 65535 or (m.group(1).startswith("[") and
                                                          not _ipv6(m.group(1)[1:-1])):
        shown = repr(url)[:80]
        raise ViewerError(f"zmq_url {shown} is not a ZeroMQ address of the form {ZMQ_URL_FORM} (PORT 1-65535), "
                          "as `lapgrasp viewer` prints it, e.g. tcp://127.0.0.1:6000")
    return url


def is_loopback(host: str, addresses: Sequence[str] = ()) -> bool:
    """Whether ``host`` keeps the viewer on this machine.

    It does for 127.0.0.0/8, ::1, ``localhost``, or a name whose resolved ``addresses`` are all loopback.

    Args:
        host: An address or a host name.
        addresses: The addresses ``host`` resolves to (:func:`check_address`), for a name.
    """
    if host.lower().rstrip(".") == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        return bool(addresses) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addresses)
    except ValueError:
        return False


def exposure_warning(host: str, addresses: Sequence[str] = ()) -> str | None:
    """The one-line warning for a server on ``host``, or ``None`` if ``host`` is loopback.

    Args:
        host: An address or a host name.
        addresses: The addresses ``host`` resolves to, for a name (see :func:`is_loopback`).
    """
    if is_loopback(host, addresses):
        return None
    try:
        where = "every interface of this machine" if ipaddress.ip_address(host).is_unspecified else host
    except ValueError:
        where = host
    return (f"`host` {host} is not a loopback address: the ZeroMQ command socket is unauthenticated, so anyone "
            f"who can reach {where} can drive the viewer (draw, replace or delete anything), and the web page "
            "is exposed too; omit `host` to keep the viewer on 127.0.0.1")


def _resolve(name: str) -> list[str]:
    """The addresses ``name`` resolves to (none when it does not)."""
    try:
        infos = socket.getaddrinfo(name, None, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        return []
    return list(dict.fromkeys(str(info[4][0]).split("%")[0] for info in infos))


def _primary_address() -> list[str]:
    """This machine's address on its default route, if it has one (a UDP ``connect`` sends nothing)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: only the route is looked up
            return [str(s.getsockname()[0])]
    except OSError:
        return []


def _interface_addresses() -> list[str]:
    """The addresses of this machine's network interfaces, where the system lists them (Linux)."""
    out: list[str] = []
    if not sys.platform.startswith("linux"):
        return out
    import fcntl
    import struct

    try:
        interfaces = [name for _, name in socket.if_nameindex()]
    except OSError:
        interfaces = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for name in interfaces:
            try:  # SIOCGIFADDR: the interface's IPv4 address
                packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))
            except OSError:  # no IPv4 address
                continue
            out.append(socket.inet_ntoa(packed[20:24]))
    try:
        with open("/proc/net/if_inet6") as f:  # one line per IPv6 address: 32 hex digits first
            out += [str(ipaddress.IPv6Address(int(line.split()[0], 16))) for line in f if line.strip()]
    except (OSError, ValueError, IndexError):
        pass
    return out


def own_names(host: str, port: int) -> list[str]:
    """The ``name:port`` forms by which a browser reaches a server on ``host``:``port``: its own origins.

    A server accepts a request's ``Host`` and ``Origin`` only among these, so a page of another site,
    or one whose name was rebound to this machine (DNS rebinding), is refused. Never a wildcard:

    - ``host`` itself and the addresses it resolves to;
    - a loopback ``host`` (127.0.0.1, the default): also ``127.0.0.1`` and ``localhost``;
    - every interface (``0.0.0.0``, ``::`` or empty): also those, this machine's host name, its fully
      qualified name, their addresses, its interfaces' addresses and its address on the default route.

    IPv6 addresses are in brackets (``[::1]:7000``), as a ``Host`` header writes them.

    Args:
        host: The address or name the server listens on.
        port: The port it listens on.
    """
    try:
        unspecified = ipaddress.ip_address(host).is_unspecified
    except ValueError:
        unspecified = not host.strip()
    names = [host, *_resolve(host)] if host.strip() else []
    if unspecified or is_loopback(host, names[1:]):
        names += ["127.0.0.1", "localhost"] + (["::1"] if _ipv6(host) else [])
    if unspecified:
        for name in dict.fromkeys((socket.gethostname(), socket.getfqdn())):
            names += [name, *_resolve(name)]
        names += _primary_address() + _interface_addresses()
    out = (f"[{n}]:{port}" if _ipv6(n) else f"{n}:{port}" for n in names if n and "*" not in n)
    return list(dict.fromkeys(name.lower() for name in out))


def foreign_request(headers: Any, names: Collection[str]) -> str | None:
    """Why a request with these headers is not from a page of this server, or ``None`` if it is.

    Its ``Host`` must be one of ``names`` (:func:`own_names`), and so must its ``Origin`` when it has one
    (a browser sends it on every websocket handshake and cross-site request) as ``http://`` or ``https://``.

    Args:
        headers: The request's headers (a mapping; tornado's ``HTTPHeaders`` ignore case).
        names: The server's own ``name:port`` forms, lower case.
    """
    host = str(headers.get("Host") or "").strip().lower()
    if host not in names:
        return f"its Host {host[:80]!r} is not this server's"
    for key in ("Origin", "Sec-WebSocket-Origin"):  # the second: old drafts of the websocket protocol
        origin = headers.get(key)
        if origin is None:
            continue
        parts = urllib.parse.urlsplit(str(origin).strip())
        if parts.scheme not in ("http", "https") or parts.netloc.lower() not in names:
            return f"its {key} {str(origin)[:80]!r} is not this server's"
    return None

def _probe(host: str, port: int, family: socket.AddressFamily = socket.AF_UNSPEC) -> None:
    """Bind ``host``:``port`` the way tornado will (SO_REUSEADDR, every address of a name), then let go."""
    from tornado.netutil import bind_sockets

    for sock in bind_sockets(port, address=host, family=family):
        sock.close()


def check_address(host: str, port: int | None = None, zmq_port: int | None = None) -> list[str]:
    """Refuse, before anything is started, an address the server could not listen on.

    Args:
        host: Must resolve to an address of this machine.
        port: The web port: ``None`` or 0 (take the first free port), else 1-65535 and free on ``host``.
        zmq_port: The ZeroMQ port, as ``port``.

    Returns:
        The addresses ``host`` resolves to.

    Raises:
        ViewerError: one line naming the port or host at fault and the fix.
    """
    for name, option, value, first in (("web port", "`port`", port, DEFAULT_WEB_PORT),
                                       ("ZeroMQ port", "`zmq_port`", zmq_port, DEFAULT_ZMQ_PORT)):
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or
                                  not 0 <= value <= 65535):
            raise ViewerError(f"{name} {value!r} ({option}) is out of range: choose 1-65535, or 0 or nothing "
                              f"to take the first free port from {first}")
    if port and port == zmq_port:
        raise ViewerError(f"`port` and `zmq_port` are both {port}: give them different ports, or omit one")
    if not isinstance(host, str) or not host.strip():
        raise ViewerError(f"`host` {host!r} is empty, which would listen on every interface: give an address "
                          "(127.0.0.1, the default, keeps the viewer on this machine)")
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as e:
        raise ViewerError(f"`host` {host} does not resolve ({getattr(e, 'strerror', None) or e}): give one of "
                          "this machine's addresses, or omit `host` for 127.0.0.1") from e
    addresses = sorted({str(info[4][0]) for info in infos})
    try:
        _probe(host, 0)
    except OSError as e:
        raise ViewerError(f"`host` {host} is not an address of this machine ({e.strerror or e}): give one of "
                          "its addresses (`ip addr` lists them), or omit `host` for 127.0.0.1") from e
    zmq_family = socket.AF_INET6 if _ipv6(host) else socket.AF_INET  # ZeroMQ binds a name's first IPv4 address
    for name, option, value, first, family in (
            ("web port", "`port`", port, DEFAULT_WEB_PORT, socket.AF_UNSPEC),
            ("ZeroMQ port", "`zmq_port`", zmq_port, DEFAULT_ZMQ_PORT, zmq_family)):
        if not value:
            continue
        try:
            _probe(host, value, family)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                why, fix = "is busy", f"choose another {option}, or omit it to take the first free one from {first}"
            elif e.errno == errno.EACCES:
                why, fix = "needs privileges", f"choose a port from 1024 for {option}, or omit it"
            else:
                why, fix = f"cannot be opened ({e.strerror or e})", f"choose another {option}, or omit it"
            raise ViewerError(f"{name} {value} ({option}) {why} on {host}: {fix}") from e
    return addresses


# -- requests ----------------------------------------------------------------------


def _number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_payload(cmd: str, data: dict[Any, Any]) -> str | None:
    import umsgpack

    if cmd == "set_transform":
        m = data.get("matrix")
        if not ((isinstance(m, list) and len(m) == 16 and all(map(_number, m))) or
                (isinstance(m, umsgpack.Ext) and len(m.data) in (64, 128))):
            return "its matrix is not 16 finite numbers"
    elif cmd == "set_object":
        obj = data.get("object")
        if not (isinstance(obj, dict) and isinstance(obj.get("object"), dict) and
                isinstance(obj["object"].get("type"), str)):
            return "its object is not a three.js object (a map whose 'object' map has a 'type')"
        for key in ("geometries", "materials", "textures", "images"):
            if key in obj and not (isinstance(obj[key], list) and all(isinstance(x, dict) for x in obj[key])):
                return f"its object's {key} is not a list of maps"
    elif cmd == "set_property":
        if not (isinstance(data.get("property"), str) and data["property"]) or "value" not in data:
            return "it has no property name or no value"
    elif cmd == "set_animation":
        anims, options = data.get("animations"), data.get("options", {})
        if not (isinstance(anims, list) and all(isinstance(a, dict) and isinstance(a.get("path"), str) and
                                                isinstance(a.get("clip"), dict) for a in anims)):
            return "its animations are not a list of {path, clip} maps"
        if not isinstance(options, dict):
            return "its options are not a map"
    return None


def check_command(cmd: str, path: bytes, payload: bytes) -> str | None:
    """Why the scene command ``cmd`` (``set_object``, ...) with these frames is malformed, or ``None``.

    The payload must be one MessagePack map whose ``type`` is ``cmd`` and whose
    ``path`` is the path frame (the browser acts on the payload, the server's
    scene tree on the frames), with the fields ``cmd`` needs.

    Args:
        cmd: The command frame, decoded.
        path: The path frame.
        payload: The payload frame.
    """
    import umsgpack

    try:
        text = path.decode("utf-8")
    except UnicodeDecodeError:
        return "the path is not UTF-8"
    stream = io.BytesIO(payload)
    try:
        data = umsgpack.unpack(stream, max_depth=MAX_DEPTH)
    except Exception as e:  # umsgpack's UnpackException family, and whatever else bad bytes raise
        return f"the payload is not MessagePack ({type(e).__name__})"
    if stream.tell() != len(payload):
        return f"the payload has {len(payload) - stream.tell()} bytes after its MessagePack"
    if not isinstance(data, dict):
        return "the payload is not a MessagePack map"
    if data.get("type") != cmd:
        return f"the payload's type {str(data.get('type'))[:40]!r} is not the command"
    if data.get("path") != text:
        return "the payload's path is not the path frame"
    problem = _check_payload(cmd, data)
    return None if problem is None else f"the payload is malformed: {problem}"


if TYPE_CHECKING:  # pragma: no cover
    class _MeshcatBridge:
        """What :class:`_Loopback` uses of meshcat's ``ZMQWebSocketBridge`` (meshcat ships no types)."""

        host: str
        web_url: str
        zmq_url: str
        context: Any  # a zmq.Context
        zmq_stream: Any  # a ZMQStream
        websocket_pool: set[Any]
        ioloop: Any  # tornado's IOLoop

        def __init__(self, zmq_url: str | None = None, host: str = DEFAULT_HOST, port: int | None = None) -> None:
            ...

        def make_app(self) -> Any:
            ...

        def handle_zmq(self, frames: list[bytes]) -> None:
            ...

        def run(self) -> None:
            ...
else:
    _MeshcatBridge = object  # at run time the bridge's own class comes after _Loopback (_bridge_class)


class _Loopback(_MeshcatBridge):
    """meshcat's bridge, listening on ``host`` only and answering every request exactly once.

    A REP socket cannot receive until it has answered, so a request left
    unanswered stops the server for every client: malformed requests get
    ``error: ...``, and a ``wait`` or ``capture_image`` that no browser
    serves gets one after :attr:`browser_timeout` seconds.

    The methods over meshcat's ``ZMQWebSocketBridge``, which :func:`_bridge_class` puts after them
    (meshcat is imported only when a server starts).
    """

    browser_timeout = BROWSER_TIMEOUT
    addresses: list[str]  # what ``host`` resolves to (:func:`check_address`)
    names: frozenset[str] = frozenset()  # its own ``name:port`` forms (:func:`own_names`), once listening
    _serial = 0  # requests received
    _awaiting = False  # the last one is not answered yet
    _capture: int | None = None  # the request whose image a browser is to send

    def make_app(self) -> Any:
        app = super().make_app()
        listen = app.listen

        def listen_on_host(port: int, **kwargs: Any) -> Any:
            kwargs.setdefault("address", self.host)
            server = listen(port, **kwargs)
            self.names = frozenset(own_names(self.host, port))  # the port it took
            return server

        app.listen = listen_on_host
        # before meshcat's routes: every request, the websocket's handshake included, is checked first; then the
        # page at the server's address is lapgrasp's live page (meshcat's scripts beside it stay meshcat's)
        app.default_router.rules[:0] = [_guard_rule(self), _live_page_rule()]
        return app

    def refusal(self, headers: Any) -> str | None:
        """Why a request with these headers is refused (:func:`foreign_request`), or ``None``.

        Args:
            headers: The request's headers.
        """
        return foreign_request(headers, self.names)

    def setup_zmq(self, url: str) -> tuple[Any, Any, str]:
        import zmq
        from zmq.eventloop.zmqstream import ZMQStream

        url = zmq_url(self.host, int(url.rsplit(":", 1)[1]))  # meshcat writes tcp://::1:6000
        sock = self.context.socket(zmq.REP)
        sock.setsockopt(zmq.LINGER, 0)
        # A ZAP domain makes libzmq refuse the legacy ZMTP 1.0/2.0 handshake, under which any bytes (a port
        # scan, an HTTP request) are read as a peer's identity and messages, after which the next client's
        # reply went astray. No ZAP handler runs, so ZMTP 3 clients (every pyzmq) connect as before.
        sock.setsockopt(zmq.ZAP_DOMAIN, b"lapgrasp-viewer")
        if _ipv6(self.host):
            sock.setsockopt(zmq.IPV6, 1)
        try:
            sock.bind(url)
        except zmq.ZMQError:
            sock.close()
            raise
        stream = ZMQStream(sock)
        stream.on_recv(self.handle_zmq)
        return sock, stream, url

    # -- answering ------------------------------------------------------

    def _reply(self, data: bytes) -> None:
        if self._awaiting:  # a second answer would be out of turn on a REP socket
            self._awaiting, self._capture = False, None
            # through the stream, which then looks for the next request: a plain socket send from a
            # timer can swallow ZeroMQ's edge-triggered wake-up, and the next request waits forever
            self.zmq_stream.send(data)

    def _refuse(self, why: str) -> None:
        print(f"lapgrasp viewer: refused a request: {why}", file=sys.stderr, flush=True)
        self._reply(b"error: " + why.encode())

    def handle_zmq(self, frames: list[bytes]) -> None:
        self._serial += 1
        self._awaiting = True
        try:
            self._handle(frames)
        except Exception as e:  # a request no check foresaw still gets its answer
            self._refuse(f"the server failed on it ({type(e).__name__}: {str(e)[:120]})")

    def _handle(self, frames: list[bytes]) -> None:
        try:
            cmd = frames[0].decode("ascii")
        except UnicodeDecodeError:
            self._refuse("the command frame is not ASCII text")
            return
        if cmd not in FRAMES:
            self._refuse(f"unknown command {cmd[:40]!r}; the server knows {', '.join(FRAMES)}")
            return
        if len(frames) != FRAMES[cmd]:
            self._refuse(f"{cmd} takes {FRAMES[cmd]} frame(s), got {len(frames)}")
            return
        if cmd == "url":
            self._reply(self.web_url.encode())
        elif cmd == "get_scene":
            super().handle_zmq(frames)  # meshcat's page of the scene tree; it answers
            self._awaiting = False
        elif cmd in ("wait", "capture_image"):
            deadline = time.monotonic() + self.browser_timeout
            self._when_browser(self._serial, deadline, cmd)
        else:
            problem = check_command(cmd, frames[1], frames[2])
            if problem is not None:
                self._refuse(f"{cmd} {frames[1][:80]!r}: {problem}")
                return
            super().handle_zmq(frames)  # meshcat's scene tree and forwarding; it answers "ok"
            self._awaiting = False

    def _when_browser(self, serial: int, deadline: float, cmd: str) -> None:
        import umsgpack

        if serial != self._serial or not self._awaiting:
            return
        if not self.websocket_pool:
            if time.monotonic() < deadline:
                self.ioloop.call_later(0.1, self._when_browser, serial, deadline, cmd)
            else:
                self._reply(f"error: no browser opened {self.web_url} within {self.browser_timeout:g} s"
                            .encode())
        elif cmd == "wait":
            self._reply(b"ok")
        else:  # the browser's answer comes back through send_image
            self._capture = serial
            self.forward_to_websockets([b"capture_image", b"", umsgpack.packb({"type": "capture_image"})])
            self.ioloop.call_later(self.browser_timeout, self._capture_timeout, serial)

    def _capture_timeout(self, serial: int) -> None:
        if self._capture == serial == self._serial:
            self._reply(f"error: no browser sent an image within {self.browser_timeout:g} s".encode())

    def send_image(self, data: str) -> None:
        import base64

        if self._capture is None or self._capture != self._serial:
            return  # an image nobody asked for (any page visitor can send one)
        try:
            image = base64.b64decode(data.split(",", 1)[1], validate=True)
        except Exception:
            self._reply(b"error: the browser's image is not a base64 data URL")
            return
        self._reply(image)

    def forward_to_websockets(self, frames: list[bytes]) -> None:
        import tornado.websocket

        for websocket in list(self.websocket_pool):
            try:
                websocket.write_message(frames[-1], binary=True)
            except tornado.websocket.WebSocketClosedError:
                pass  # closing: its on_close drops it from the pool


def _guard_rule(bridge: _Loopback) -> Any:
    """The tornado rule, first of the bridge's, that answers 403 to a request from no page of the bridge."""
    from tornado.httputil import HTTPServerRequest
    from tornado.routing import Matcher, Rule
    from tornado.web import RequestHandler

    class Foreign(Matcher):
        def match(self, request: HTTPServerRequest) -> dict[str, Any] | None:
            return None if bridge.refusal(request.headers) is None else {}

    class Refused(RequestHandler):
        def prepare(self) -> None:
            why = bridge.refusal(self.request.headers) or "it comes from no page of this server"
            print(f"lapgrasp viewer: refused a request: {self.request.method} {self.request.path[:80]!r}: {why}",
                  file=sys.stderr, flush=True)
            self.set_status(403)
            self.set_header("Content-Type", "text/plain; charset=utf-8")
            self.finish(f"lapgrasp viewer: refused: {why}; open {bridge.web_url} on this machine (pages of "
                        "other sites, and names rebound to this machine, cannot use the viewer)\n")

    return Rule(Foreign(), Refused)

def _live_page_rule() -> Any:
    """The tornado rule that answers the server's page (``/static/``, ``/static/index.html``) with the live page.

    :func:`lapgrasp.viewer.page.live_html`: meshcat's viewer with the replay's title, heading, legend and time
    readout, which it reads from the scene, so the page at :attr:`web_url` says what a replay says.
    """
    from tornado.routing import PathMatches, Rule
    from tornado.web import RequestHandler

    from .page import live_html

    class LivePage(RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.finish(live_html())

    return Rule(PathMatches(r"/static/(?:index\.html)?"), LivePage)


@functools.cache
def _bridge_class() -> type[_Loopback]:
    """The loopback bridge's class: :class:`_Loopback` over meshcat's ``ZMQWebSocketBridge``."""
    from .._io import require

    require("meshcat", "viewer", "the viewer server")

    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(_Loopback, ZMQWebSocketBridge):  # type: ignore[misc]  # meshcat's class is Any to mypy
        __doc__ = _Loopback.__doc__

    return LoopbackBridge


def make_bridge(host: str = DEFAULT_HOST, port: int | None = None, zmq_port: int | None = None,
                browser_timeout: float = BROWSER_TIMEOUT) -> _Loopback:
    """Meshcat's ZMQ-websocket bridge with its web server bound to ``host``.

    Args:
        host: Address to listen on; the default keeps the viewer on this machine.
        port: Web port; ``None`` or 0 takes the first free one from 7000.
        zmq_port: ZeroMQ port; ``None`` or 0 takes the first free one from 6000.
        browser_timeout: Seconds a ``wait`` or ``capture_image`` request waits for a browser.

    Raises:
        ViewerError: the address is refused by :func:`check_address` (before anything
            is bound), or the server cannot start.
    """
    addresses = check_address(host, port, zmq_port)
    if not browser_timeout > 0:
        raise ViewerError(f"browser_timeout must be > 0 s, got {browser_timeout}")
    port, zmq_port = port or None, zmq_port or None
    try:
        bridge = _bridge_class()(zmq_url=None if zmq_port is None else zmq_url(host, zmq_port), host=host,
                                 port=port)
    except OSError as e:  # taken between the check and the bind
        raise ViewerError(f"cannot listen on {host} (web port {port or 'from 7000'}): {e.strerror}; the port "
                          "is busy. Choose another `port`, or omit it to take a free one") from e
    except Exception as e:  # zmq.error.ZMQError for a busy ZeroMQ port
        raise ViewerError(f"cannot start the viewer server on {host}: {e}") from e
    bridge.browser_timeout = browser_timeout
    bridge.addresses = addresses
    if _ipv6(host):
        bridge.web_url = bridge.web_url.replace(f"//{host}:", f"//[{host}]:")
    return bridge


def serve(argv: Sequence[str] | None = None) -> int:
    """Run a viewer server in the foreground until interrupted.

    Args:
        argv: The command line's arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0, or 2 for an address refused.
    """
    parser = argparse.ArgumentParser(prog="lapgrasp viewer", description="Serve the Meshcat viewer on loopback.")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address to listen on (default 127.0.0.1; another address exposes the viewer: "
                             "the ZeroMQ socket is unauthenticated)")
    parser.add_argument("--port", type=int, default=None,
                        help="web port, 1-65535 (default, or 0: the first free one from 7000)")
    parser.add_argument("--zmq-port", type=int, default=None,
                        help="ZeroMQ port, 1-65535 (default, or 0: the first free one from 6000)")
    parser.add_argument("--browser-timeout", type=float, default=BROWSER_TIMEOUT,
                        help=f"seconds a wait or capture_image request waits for a browser (default "
                             f"{BROWSER_TIMEOUT:g}); the server answers no one else meanwhile")
    ns = parser.parse_args(argv)
    try:
        bridge = make_bridge(ns.host, ns.port, ns.zmq_port, ns.browser_timeout)
    except ViewerError as e:
        print(f"{_ERROR_PREFIX}{command_line(str(e))}", file=sys.stderr)
        return 2
    if (warning := exposure_warning(ns.host, getattr(bridge, "addresses", ()))) is not None:
        print(f"lapgrasp viewer: warning: {command_line(warning)}", file=sys.stderr, flush=True)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


class ViewerServer:
    """A viewer server in a subprocess: started on construction, stopped by :meth:`stop`.

    Args:
        host, port, zmq_port, browser_timeout: As :func:`make_bridge`; the address is checked
            here, before the subprocess starts, and a ``host`` other than loopback warns.
        timeout: Seconds to wait for the server to report its addresses.

    Attributes:
        zmq_url: Where clients send scene commands.
        web_url: The page to open in a browser.
        log: The last 500 lines the server wrote to stderr (refused requests, browsers coming and going).

    Raises:
        ViewerError: the address is refused, or the server exits or stays silent at start.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int | None = None, zmq_port: int | None = None,
                 timeout: float = 10.0, browser_timeout: float = BROWSER_TIMEOUT) -> None:
        addresses = check_address(host, port, zmq_port)
        if not browser_timeout > 0:
            raise ViewerError(f"browser_timeout must be > 0 s, got {browser_timeout}")
        if (warning := exposure_warning(host, addresses)) is not None:
            warnings.warn(warning, UserWarning, stacklevel=2)
        cmd = [sys.executable, "-m", "lapgrasp.viewer", "--host", host,
               "--browser-timeout", repr(float(browser_timeout))]
        if port is not None:
            cmd += ["--port", str(port)]
        if zmq_port is not None:
            cmd += ["--zmq-port", str(zmq_port)]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.zmq_url = self.web_url = ""
        self.log: collections.deque[str] = collections.deque(maxlen=500)
        self._drainer: threading.Thread | None = None
        lines: list[str] = []
        reader = threading.Thread(target=self._read, args=(lines,), daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (self.zmq_url and self.web_url):
            if self.process.poll() is not None:
                err = self.process.stderr.read().strip().splitlines() if self.process.stderr else []
                raise ViewerError(next((library_words(e[len(_ERROR_PREFIX):]) for e in reversed(err)
                                        if e.startswith(_ERROR_PREFIX)),
                                       f"the viewer server exited at start: {err[-1] if err else 'no message'}"))
            for line in list(lines):
                if m := re.match(r"zmq_url=(\S+)", line):
                    self.zmq_url = m.group(1)
                if m := re.match(r"web_url=(\S+)", line):
                    self.web_url = m.group(1)
            time.sleep(0.02)
        if not (self.zmq_url and self.web_url):
            self.stop()
            raise ViewerError(f"the viewer server did not report its addresses within {timeout:g} s")
        # drain stderr so a chatty server never blocks on a full pipe
        self._drainer = threading.Thread(target=self._drain, daemon=True)
        self._drainer.start()

    def _read(self, lines: list[str]) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            lines.append(line.strip())

    def _drain(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.log.append(line.rstrip("\n"))

    def stop(self) -> None:
        """Stop the server (idempotent)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self._drainer is not None:
            self._drainer.join(2.0)  # the rest of the log

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

