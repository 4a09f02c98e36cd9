"""A Meshcat server that listens where it says it does.

meshcat 0.3.2's ``meshcat-server`` prints ``127.0.0.1`` but its web server
listens on every interface (tornado's ``listen(port)`` binds ``0.0.0.0`` and
``[::]``), which exposes the viewer to the network. :class:`LoopbackBridge`
is meshcat's own bridge with its web server bound to ``host`` (127.0.0.1 by
default); its ZeroMQ socket already binds ``host``.

Run it with ``lapgrasp viewer`` or ``python -m lapgrasp.viewer_server``; from
Python, :class:`ViewerServer` starts one in a subprocess and stops it.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

from .exceptions import LapgraspError

DEFAULT_HOST = "127.0.0.1"


class ViewerError(LapgraspError, RuntimeError):
    """The viewer cannot start, reach its server, or show what it was given."""


def make_bridge(host: str = DEFAULT_HOST, port: int | None = None, zmq_port: int | None = None):
    """Meshcat's ZMQ-websocket bridge with its web server bound to ``host``.

    Args:
        host: Address to listen on; the default keeps the viewer on this machine.
        port: Web port; ``None`` takes the first free one from 7000.
        zmq_port: ZeroMQ port; ``None`` takes the first free one from 6000.
    """
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port, **kwargs):
                kwargs.setdefault("address", self.host)
                return listen(port, **kwargs)

            app.listen = listen_on_host
            return app

    zmq_url = None if zmq_port is None else f"tcp://{host}:{zmq_port}"
    try:
        return LoopbackBridge(zmq_url=zmq_url, host=host, port=port)
    except OSError as e:
        raise ViewerError(f"cannot listen on {host}:{port}: {e.strerror}; the port is busy or the address is "
                          "not this machine's. Choose another --port, or omit it to take a free one") from e
    except Exception as e:  # zmq.error.ZMQError for a busy ZeroMQ port
        raise ViewerError(f"cannot start the viewer server on {host}: {e}") from e


def serve(argv: Sequence[str] | None = None) -> int:
    """Run a viewer server in the foreground until interrupted."""
    parser = argparse.ArgumentParser(prog="lapgrasp viewer", description="Serve the Meshcat viewer on loopback.")
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address to listen on (default 127.0.0.1; another address exposes the viewer)")
    parser.add_argument("--port", type=int, default=None, help="web port (default: first free from 7000)")
    parser.add_argument("--zmq-port", type=int, default=None, help="ZeroMQ port (default: first free from 6000)")
    ns = parser.parse_args(argv)
    try:
        bridge = make_bridge(ns.host, ns.port, ns.zmq_port)
    except ViewerError as e:
        print(f"lapgrasp viewer: error: {e}", file=sys.stderr)
        return 2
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
        host, port, zmq_port: As :func:`make_bridge`.
        timeout: Seconds to wait for the server to report its addresses.

    Attributes:
        zmq_url: Where clients send scene commands.
        web_url: The page to open in a browser.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int | None = None, zmq_port: int | None = None,
                 timeout: float = 10.0):
        cmd = [sys.executable, "-m", "lapgrasp.viewer_server", "--host", host]
        if port is not None:
            cmd += ["--port", str(port)]
        if zmq_port is not None:
            cmd += ["--zmq-port", str(zmq_port)]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.zmq_url = self.web_url = ""
        lines: list[str] = []
        reader = threading.Thread(target=self._read, args=(lines,), daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (self.zmq_url and self.web_url):
            if self.process.poll() is not None:
                err = self.process.stderr.read().strip().splitlines() if self.process.stderr else []
                raise ViewerError(next((e.split("error: ", 1)[-1] for e in reversed(err) if "error" in e),
                                       "the viewer server exited at start"))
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
        threading.Thread(target=self._drain, daemon=True).start()

    def _read(self, lines: list[str]) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            lines.append(line.strip())

    def _drain(self) -> None:
        assert self.process.stderr is not None
        for _ in self.process.stderr:
            pass

    def stop(self) -> None:
        """Stop the server (idempotent)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


if __name__ == "__main__":
    sys.exit(serve())
