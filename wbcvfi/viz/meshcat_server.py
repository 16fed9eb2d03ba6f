"""``python -m wbcvfi.viz.meshcat_server``: meshcat's ZMQ/websocket server with two fixes.

meshcat 0.3.2's ``meshcat-server`` (:mod:`meshcat.servers.zmqserver`) has two problems that
this wrapper fixes, and is otherwise the same server (same commands, same viewer files):

1. **The request after "wait" is never answered.** The server answers ``wait`` from an IOLoop
   timer with a raw ``zmq_socket.send``, outside its ``ZMQStream`` handler. The ZMQ file
   descriptor is edge-triggered: that send consumes the "readable" edge, the stream is not
   told to look again, and the client's next request (the first ``display()`` after
   ``Visualizer.wait()``) sits unread until some other socket event arrives — the caller times
   out. Here the answer goes through ``zmq_stream.send`` (the stream then re-checks the socket).
2. **The web port listens on every interface** (``app.listen(port)`` with no address). Here it
   listens on ``--host`` (default 127.0.0.1), like the ZMQ port.

One command is added: ``browsers`` answers at once with the number of connected browsers
(meshcat's ``wait`` cannot be given up: a REP socket cannot read another request until it has
answered, so a client that stops waiting leaves the server stuck until a browser comes).

The server prints ``zmq_url=...`` and ``web_url=...`` on stdout, like meshcat's, and ends on
SIGTERM, SIGINT or SIGHUP.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import Any

from meshcat.servers.zmqserver import ZMQWebSocketBridge
from tornado.ioloop import PeriodicCallback

#: The address both ports bind to unless asked otherwise.
DEFAULT_HOST = "127.0.0.1"


class Bridge(ZMQWebSocketBridge):
    """meshcat's bridge, binding the web port to ``host`` and answering ``wait`` through the stream."""

    def make_app(self) -> Any:
        app = super().make_app()
        listen = app.listen

        def listen_on_host(port: int, **kwargs: Any) -> Any:  # meshcat calls app.listen(port)
            return listen(port, address=self.host, **kwargs)

        app.listen = listen_on_host
        return app

    def handle_zmq(self, frames: list[bytes]) -> None:
        if frames[0] == b"browsers":  # extra command: how many browsers are connected (answers at once)
            self.zmq_socket.send(str(len(self.websocket_pool)).encode("ascii"))
        else:
            super().handle_zmq(frames)

    def wait_for_websockets(self) -> None:
        if self.websocket_pool:
            self.zmq_stream.send(b"ok")  # not zmq_socket.send: see the module docstring (fix 1)
        else:
            self.ioloop.call_later(0.1, self.wait_for_websockets)


def _alive(pid: int) -> bool:
    """True while process ``pid`` exists (a parent that died leaves this process to init: ppid changes)."""
    if os.getppid() != pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def main(argv: list[str] | None = None) -> None:
    """Run the server until SIGTERM / SIGINT / SIGHUP."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address of the ZMQ and web ports (default 127.0.0.1; 0.0.0.0 = every interface)")
    parser.add_argument("--zmq-url", default=None, help="ZMQ URL to bind (default tcp://HOST:6000 or the next free)")
    parser.add_argument("--port", type=int, default=None, help="web port (default 7000 or the next free)")
    parser.add_argument("--parent", type=int, default=None,
                        help="end when the process with this id ends (checked every 0.5 s)")
    args = parser.parse_args(argv)
    bridge = Bridge(zmq_url=args.zmq_url, host=args.host, port=args.port)
    if args.parent is not None:
        def check_parent() -> None:
            if not _alive(args.parent):
                bridge.ioloop.stop()

        PeriodicCallback(check_parent, 500).start()

    def stop(signum: int, frame: Any) -> None:
        bridge.ioloop.add_callback(bridge.ioloop.stop)  # thread- and signal-safe

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, stop)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    finally:
        bridge.zmq_socket.close(linger=0)
    sys.exit(0)


if __name__ == "__main__":
    main()
