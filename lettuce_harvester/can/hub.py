"""can_hub: one CAN bus shared by processes on this machine, over loopback only.

The CAN bridge and the emulated actuator ECU (inside sim_vehicle) run in different processes.
python-can's ``virtual`` bus only connects objects inside one process, and ``udp_multicast``
sends through the LAN interface (frames leave the machine; two simulations on one network hear
each other), so neither can join them. The hub uses python-can-remote (a kept python-can
interface plugin, ``interface: remote``): its server holds one ``virtual`` bus and relays every
frame between the websocket clients connected to it. This module only binds that server to a
loopback address (127.0.0.0/8 or ::1; anything else is refused) and gives it a clean exit:

    ros2 run lettuce_harvester can_hub                     # ws://127.0.0.1:54701/
    python -m lettuce_harvester.can.hub --port 54702

Clients open ``can.Bus(interface="remote", channel="ws://127.0.0.1:54701/")`` (``bus.interface:
remote``, ``bus.channel: ws://127.0.0.1:54701/`` in the params files). A client whose hub is
not there yet (or went away) sees a bus that cannot be opened (or a receive error) and
reconnects with back-off (``can.bus.BusManager``); the bridge sends STOP meanwhile.

On SIGINT / SIGTERM the hub stops accepting, keeps relaying until its clients have gone (at
most ``--linger`` seconds, default 1 s) so that a bridge stopping in the same Ctrl-C still gets
its last STOP frame through to the ECU, then exits 0. ``--ros-args ...`` (added by ``ros2 run``
and launch) is ignored.
"""

from __future__ import annotations

import argparse
import errno
import ipaddress
import logging
import socketserver
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from ..stop_signals import StopSignals

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 54701
DEFAULT_CHANNEL = "harvester"

log = logging.getLogger(__name__)


def check_loopback(host: str) -> str:
    """``host`` if it is a loopback address (``localhost`` -> 127.0.0.1); ValueError otherwise."""
    if host == "localhost":
        return DEFAULT_HOST
    try:
        addr = ipaddress.ip_address(host)
    except ValueError as exc:
        raise ValueError(f"can_hub host {host!r} is not an IP address; expected a loopback "
                         "address such as 127.0.0.1 or ::1") from exc
    if not addr.is_loopback:
        raise ValueError(f"can_hub host {host!r} is not a loopback address: the hub serves "
                         "this machine only (127.0.0.1 or ::1)")
    return host


def hub_url(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> str:
    """The ``bus.channel`` of a client of the hub at ``host``:``port``."""
    name = f"[{host}]" if ":" in host else host
    return f"ws://{name}:{port}/"


CLIENT_LEFT_ERRNOS = frozenset({errno.EPIPE, errno.ECONNRESET, errno.ECONNABORTED,
                                 errno.ENOTCONN, errno.ESHUTDOWN})
"""Socket errors that mean the peer has gone (broken pipe, reset, aborted, not connected,
shut down), as when every process stops at once."""


def client_left(exc: BaseException | None) -> bool:
    """Whether ``exc`` is a socket error of a client that has gone (CLIENT_LEFT_ERRNOS), not
    some other failure (a bus that cannot be opened, a file error, a bug)."""
    return isinstance(exc, OSError) and exc.errno in CLIENT_LEFT_ERRNOS


def _handle_error(server: Any, request: object, client_address: object) -> None:
    """The hub server's ``handle_error`` (a client's request thread): a client that left
    while the hub was relaying to it is a debug line, not socketserver's traceback on stderr;
    any other error keeps its traceback."""
    exc = sys.exc_info()[1]
    if client_left(exc):
        log.debug("client %s left: %s", client_address, exc)
        return
    socketserver.BaseServer.handle_error(server, request, client_address)


def quiet_departed_clients(previous: Callable[[threading.ExceptHookArgs], object]
                           ) -> Callable[[threading.ExceptHookArgs], None]:
    """A ``threading.excepthook`` for the hub's process: python-can-remote sends a client
    its frames from a thread of its own (``_send_to_client``) that dies on the client's
    socket error when the client has gone; that is a debug line. Every other uncaught
    exception, of that thread or any other, goes to ``previous``."""

    def hook(args: threading.ExceptHookArgs) -> None:
        thread = args.thread
        if client_left(args.exc_value) and thread is not None and (
                "_send_to_client" in thread.name):
            log.debug("%s: client left: %s", thread.name, args.exc_value)
            return
        previous(args)

    return hook


class CanHub:
    """A python-can-remote server on a loopback address holding one virtual bus."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 channel: str = DEFAULT_CHANNEL) -> None:
        """``port`` 0 picks a free port (see ``port`` / ``url``)."""
        import socket

        from can_remote.server import RemoteServer

        host = check_loopback(host)
        attrs: dict[str, Any] = {"handle_error": _handle_error}
        if ":" in host:  # IPv6 loopback
            attrs["address_family"] = socket.AF_INET6
        server_cls: Any = type("HubServer", (RemoteServer,), attrs)
        self.server = server_cls(host, port, interface="virtual", channel=channel)
        self.host = host
        self.channel = channel
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self.server.server_address[1])

    @property
    def url(self) -> str:
        return hub_url(self.host, self.port)

    @property
    def clients(self) -> int:
        """Clients connected now."""
        return len(self.server.clients)

    def start(self) -> CanHub:
        """Serve in a background thread; returns self."""
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={
            "poll_interval": 0.05}, name="can_hub", daemon=True)
        self._thread.start()
        return self

    def stop(self, linger_s: float = 0.0) -> None:
        """Wait up to ``linger_s`` for the clients to leave, then stop serving and close."""
        deadline = time.monotonic() + max(0.0, linger_s)
        while self.clients and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._thread is not None:
            self.server.shutdown()
            self._thread.join(timeout=2.0)
            self._thread = None
        self.server.server_close()
        for client in list(self.server.clients):  # connections outlive serve_forever: close
            client.running = False
            try:
                client.terminate(ConnectionAbortedError("can_hub stopped"))
            except OSError as exc:
                log.debug("closing a client: %s", exc)

    def __enter__(self) -> CanHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    """``can_hub [--host 127.0.0.1] [--port 54701] [--channel harvester] [--linger 1.0]``."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in args_in:  # ros2 run / launch append ROS arguments: not ours
        args_in = args_in[:args_in.index("--ros-args")]
    parser = argparse.ArgumentParser(prog="can_hub", description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default=DEFAULT_HOST, help="loopback address to listen on")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (0: any free)")
    parser.add_argument("--channel", default=DEFAULT_CHANNEL, help="name of the shared bus")
    parser.add_argument("--linger", type=float, default=1.0,
                        help="on a stop signal, relay for up to this long while clients are "
                        "still connected, seconds")
    args = parser.parse_args(args_in)
    threading.excepthook = quiet_departed_clients(threading.excepthook)
    stop = StopSignals().install()
    logging.basicConfig(level=logging.WARNING, format="[can_hub] %(levelname)s %(message)s")
    try:
        hub = CanHub(args.host, args.port, args.channel).start()
    except (ValueError, OSError) as exc:
        print(f"[can_hub] cannot serve: {exc}", file=sys.stderr)
        return 1
    print(f"[can_hub] CAN bus {args.channel!r} at {hub.url} (this machine only)", flush=True)
    while not stop.requested:
        time.sleep(0.05)
    hub.stop(args.linger)
    print("[can_hub] stopped", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
