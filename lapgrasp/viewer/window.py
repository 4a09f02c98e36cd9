"""A meshcat window that keeps the scene tree, as meshcat's own server keeps it, and sends to a server if any.

So a replay needs no server (:meth:`SceneWindow.html` writes the tree into a page), and a live viewer sends
each command to one too (:mod:`lapgrasp.viewer.server`, loopback only).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..exceptions import ViewerError
from .page import CLOCK_NODE, PAGE_NODE, PageData, Swatch, page_data, replay_html
from .server import check_zmq_url

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    import zmq

#: Seconds to wait for a viewer server before giving up.
CONNECT_TIMEOUT = 5.0


class SceneWindow:
    """A meshcat window that keeps the scene tree, and sends to a server if given one.

    Args:
        zmq_url: A running viewer server's ZeroMQ address, ``tcp://HOST:PORT``, or ``None`` (offline).
        timeout: Seconds to wait for the server's answer to any command.

    Raises:
        ViewerError: ``zmq_url`` is not of that form, the server does not answer within
            ``timeout``, or it answers with something other than its web address.
    """

    def __init__(self, zmq_url: str | None = None, timeout: float = CONNECT_TIMEOUT) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.title = "lapgrasp replay"  # the page's title
        #: Lines of the page's heading, over the scene at the top left: (text, kind) pairs, kind ``"run"``
        #: (the scenario, in bold), ``"controller"`` or ``"metrics"`` (each line's class is ``lg-KIND``).
        self.heading: list[tuple[str, str]] = []
        #: Lines of the legend, at the bottom left: each a text, or a list of texts and :class:`Swatch` marks.
        self.legend: list[str | list[str | Swatch]] = []
        #: The start [s] of the run the page shows (the time its controls show is this plus meshcat's
        #: animation time), or ``None`` for a page without a run (no controls).
        self.t0: float | None = None
        #: Applied to each command's data before it is kept and sent (the ghost's material), or ``None``.
        self.rewrite: Callable[[dict[str, Any]], dict[str, Any]] | None = None
        self.zmq_url = None if zmq_url is None else check_zmq_url(zmq_url)
        self.web_url: str | None = None
        self.timeout = timeout
        self._socket: zmq.Socket[bytes] | None = None
        self._clock = False  # a live play's clock is in the scene
        if zmq_url is not None:
            self._connect()
            reply = self._request([b"url"])
            try:
                url = reply.decode("utf-8")
            except UnicodeDecodeError:
                url = ""
            if not re.fullmatch(r"https?://[!-~]+", url):  # printable, no spaces: it goes into HTML and terminals
                self.close()
                raise ViewerError(f"the server at {zmq_url} answered the URL request with {reply[:60]!r}, not a "
                                  "web address: is it a `lapgrasp viewer`?")
            self.web_url = url
            self._connect()  # meshcat reconnects after asking for the URL, so do we

    def _connect(self) -> None:
        import zmq

        if self.zmq_url is None:  # an offline window: no server to connect to
            raise ViewerError("this scene window is offline: give it a zmq_url to connect to a viewer server")
        if self._socket is not None:
            self._socket.close(linger=0)
        socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.REQ)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.IPV6, 1)  # tcp://[::1]:PORT; IPv4 addresses connect as before
        socket.connect(self.zmq_url)
        self._socket = socket

    def _request(self, frames: list[bytes]) -> bytes:
        import zmq

        if self._socket is None:  # closed: by close(), or after a request timed out
            raise ViewerError(f"the connection to the viewer server at {self.zmq_url} is closed")
        try:
            self._socket.send_multipart(frames)
            return self._socket.recv()
        except zmq.Again as e:
            self._socket.close(linger=0)
            self._socket = None
            raise ViewerError(f"no viewer server answered at {self.zmq_url} within {self.timeout:g} s; "
                              "start one with `lapgrasp viewer` or let the viewer start its own") from e

    def send(self, command: Any) -> None:
        """Record ``command`` in the scene tree and forward it to the server, if any.

        Args:
            command: A meshcat command (``meshcat.commands.SetObject``, ...): what it ``lower()``-s to is kept.

        Raises:
            ViewerError: The server refused the command, or did not answer in time.
        """
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        if self.rewrite is not None:
            data = self.rewrite(data)
        kind, path = data["type"], [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        if kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object, node.properties = packed, []
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "set_animation":
            find_node(self.tree, path).animation = packed
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree.clear()
        if self._socket is not None:
            reply = self._request([kind.encode(), data["path"].encode(), packed])
            if reply != b"ok":
                raise ViewerError(f"the viewer server at {self.zmq_url} refused {kind} {data['path']!r}: "
                                  f"{reply[:200].decode('utf-8', 'replace')}")

    def html(self) -> str:
        """The scene as one self-contained HTML page (meshcat's viewer inlined), with its title and legend."""
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        commands = []
        for node in walk(self.tree):
            for packed in ([node.object] if node.object else []) + node.properties + \
                          ([node.transform] if node.transform else []) + ([node.animation] if node.animation else []):
                commands.append(create_command(packed))
        script = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
        return replay_html(self.title, commands, script)

    def publish(self) -> None:
        """Put the page's title, heading, legend and start time into the scene (:data:`PAGE_NODE`).

        The replay and the live page read them from there (:mod:`lapgrasp.viewer.page`): call it after changing
        them.

        Raises:
            ViewerError: The server refused the command, or did not answer in time.
        """
        self.send(PageData(PAGE_NODE, page_data(self.title, self.heading, self.legend, self.t0)))

    def publish_clock(self, t: float | None, end: float = 0.0) -> None:
        """Show the time of a live play in the page (:data:`CLOCK_NODE`), or take it away (``t=None``).

        Args:
            t: The run's time shown [s], or ``None`` to remove the clock (an animation's time shows instead).
            end: The run's last time played [s].

        Raises:
            ViewerError: The server refused the command, or did not answer in time.
        """
        from meshcat.commands import Delete
        from meshcat.path import Path as MeshcatPath

        if t is None:
            if self._clock:
                self.send(Delete(MeshcatPath(tuple(p for p in CLOCK_NODE.split("/") if p))))
                self._clock = False
            return
        self.send(PageData(CLOCK_NODE, {"t": float(t), "end": float(end)}))
        self._clock = True

    def close(self) -> None:
        """Close the connection to the server."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
