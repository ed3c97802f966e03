"""The pieces under :class:`gcs.link.VesselLink`: opening a connection, waiting for
messages, and pinning a UDP link to its peer's address.

- :func:`parse_connection` / :func:`open_mavlink2`: MAVProxy-style connection strings
  (``udpout:host:port``, ``udpin:host:port``, ``tcp:host:port``, serial ``device,baud``)
  to a pymavlink connection that speaks MAVLink 2 (signing-capable) from the start;
- :class:`MessageWaiter`: collects the messages matching a predicate, fed by the link's
  receive loop (command ACKs, parameter values);
- :class:`UdpPeerLock`: the source-address rule (README "Security").
"""

from __future__ import annotations

import contextlib
import errno
import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from asv_interface.endpoints import is_loopback, split_host_port
from asv_interface.signing import SecureMAVLink

log = logging.getLogger("gcs.link")

MAVLinkMessage = Any  # pymavlink MAVLink_message (untyped library)
_URL_PREFIXES = ("udpout:", "udpin:", "udp:", "udpbcast:", "tcp:", "tcpin:", "uds:", "unix:",
                 "mcast:", "ws:", "wss:", "wsserver:")
DEFAULT_SERIAL_BAUD = 57600


def parse_connection(connection: str) -> tuple[str, int | None]:
    """MAVProxy-style connection string -> (pymavlink device, baud or None).

    >>> parse_connection("udpout:127.0.0.1:14550")
    ('udpout:127.0.0.1:14550', None)
    >>> parse_connection("/dev/ttyUSB0,57600")
    ('/dev/ttyUSB0', 57600)
    >>> parse_connection("/dev/ttyACM0")
    ('/dev/ttyACM0', 57600)
    """
    s = connection.strip()
    if not s:
        raise ValueError("empty MAVLink connection string")
    if s.startswith(_URL_PREFIXES):
        return s, None
    if "," in s:
        device, baud = s.rsplit(",", 1)
        try:
            b = int(baud)
        except ValueError:
            raise ValueError(f"{connection!r}: baud rate {baud!r} is not an integer") from None
        if b <= 0 or not device:
            raise ValueError(f"{connection!r}: expected 'device,baud'")
        return device, b
    if ":" in s:  # bare host:port -> pymavlink's legacy UDP (listen)
        return s, None
    return s, DEFAULT_SERIAL_BAUD


def open_mavlink2(connection: str, source_system: int, source_component: int) -> Any:
    """Open a pymavlink connection that sends MAVLink 2 from the start.

    pymavlink picks the wire version from a process-wide environment variable; instead of
    touching that, this gives the connection its own MAVLink 2 codec (which also parses
    MAVLink 1 frames) and disables the auto-switch that would rewrite the global.
    """
    device, baud = parse_connection(connection)
    kwargs: dict[str, Any] = {"source_system": source_system,
                              "source_component": source_component}
    if baud is not None:
        kwargs["baud"] = baud
    if device.startswith("tcp:"):
        kwargs.update(autoreconnect=True)
    conn = mavutil.mavlink_connection(device, **kwargs)
    conn.mav = SecureMAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    return conn


class MessageWaiter:
    """Collects messages matching a predicate (fed by the link's receive loop)."""

    def __init__(self, predicate: Callable[[MAVLinkMessage], bool]) -> None:
        self._predicate = predicate
        self._cond = threading.Condition()
        self._items: deque[MAVLinkMessage] = deque()
        self._interrupted = False

    def offer(self, msg: MAVLinkMessage) -> None:
        try:
            match = self._predicate(msg)
        except Exception:  # a bad predicate must not break the receive loop
            log.exception("waiter predicate failed")
            return
        if match:
            with self._cond:
                self._items.append(msg)
                self._cond.notify_all()

    def wait(self, timeout_s: float) -> MAVLinkMessage | None:
        """The next matching message, or None on timeout or :meth:`interrupt`."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._items and not self._interrupted:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            if self._items:
                return self._items.popleft()
            return None

    def drain(self) -> list[MAVLinkMessage]:
        with self._cond:
            items = list(self._items)
            self._items.clear()
            return items

    def interrupt(self) -> None:
        with self._cond:
            self._interrupted = True
            self._cond.notify_all()

    @property
    def interrupted(self) -> bool:
        return self._interrupted


class UdpPeerLock:
    """Which source address a UDP link takes datagrams from (see :mod:`gcs.link`).

    ``udpout:``: only the address it sends to (the socket is connected, and bound to
    loopback when the peer is on loopback); ``udpin:``: the first address that delivered
    a valid message from the target (:meth:`lock_onto_last_sender`), every other address
    ignored and counted from then on; ``udp_peer="host:port"``: only that address;
    ``"any"``: no lock. Not a UDP connection: nothing to do.
    """

    def __init__(self, conn: Any, name: str, udp_peer: str = "") -> None:
        self._conn = conn
        self.name = name
        self.foreign_rx = 0  # datagrams from an address other than the peer (dropped)
        self._peer: tuple[str, int] | None = None
        self.locked = False
        self.fast_path = False  # a UDP link: the hub reads its socket itself (accept())
        #: the socket is connected to the locked peer (``udpout:``): the kernel delivers
        #: only the peer's datagrams, so every one is accepted (read without its address)
        self.connected = False
        self._last_src: tuple[str, int] | None = None
        self._setup(udp_peer)

    @property
    def send_address(self) -> tuple[str, int] | None:
        """Where a ``udpout:`` link's datagrams go (resolved), None for any other link."""
        conn = self._conn
        if (not self.fast_path or self._peer is None or conn.udp_server
                or getattr(conn, "broadcast", False) or self._any):
            return None
        host, port = conn.destination_addr
        try:
            if socket.gethostbyname(host) != self._peer[0] or int(port) != self._peer[1]:
                return None  # udp_peer names another address than the destination
        except OSError:
            return None
        return self._peer

    @property
    def peer_text(self) -> str:
        """The address locked onto as "host:port" ("" until then / not UDP)."""
        return f"{self._peer[0]}:{self._peer[1]}" if self.locked and self._peer else ""

    def _setup(self, udp_peer: str) -> None:
        conn = self._conn
        if not isinstance(conn, mavutil.mavudp):
            return
        if udp_peer == "any":
            self._any = True
            self.fast_path = True
            return
        try:
            if udp_peer:
                host, port = split_host_port(udp_peer)
                self._peer = (socket.gethostbyname(host), port)
                self.locked = True
            elif not conn.udp_server:  # udpout: the peer is where we send
                host, port = conn.destination_addr
                ip = socket.gethostbyname(host)
                self._peer = (ip, int(port))
                self.locked = True
                with contextlib.suppress(OSError):
                    if is_loopback(ip):
                        conn.port.bind(("127.0.0.1", 0))
                    conn.port.connect(self._peer)  # the kernel drops datagrams from others
                    self.connected = True
        except (OSError, ValueError) as exc:  # unresolvable name: lock onto the first peer
            log.warning("%s: cannot resolve the UDP peer (%s); locking onto the first one",
                        self.name, exc)
            self._peer, self.locked = None, False
        conn.recv = self.recv
        self.fast_path = True

    _any = False  # "any": no lock (only the clients of a udpin: link are tracked)

    def accept(self, addr: tuple[str, int]) -> bool:
        """Whether a datagram from ``addr`` is taken (counted as foreign if not); the
        receive path of :meth:`recv`, for a caller that reads the socket itself."""
        if self.locked and addr != self._peer:
            self.foreign_rx += 1
            return False
        self._last_src = addr
        conn = self._conn
        if conn.udp_server:
            if self.locked:
                if len(conn.clients) != 1 or addr not in conn.clients:
                    conn.clients = {addr}
            else:
                conn.clients.add(addr)
            conn.clients_last_alive[addr] = time.time()
        return True

    def recv(self, n: int | None = None) -> bytes | str:
        """pymavlink's recv for this connection: the next datagram from the peer."""
        conn = self._conn
        while True:
            try:
                data, addr = conn.port.recvfrom(65535)
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    return ""
                raise
            if self.accept(addr):
                return data

    def lock_onto_last_sender(self) -> None:
        """A valid message came from the target: its sender's address is the peer now."""
        conn = self._conn
        if self.locked or self._last_src is None or not isinstance(conn, mavutil.mavudp):
            return
        if self._any:  # "any": no lock
            return
        self._peer = self._last_src
        self.locked = True
        conn.clients = {self._peer}
        log.info("%s: locked onto %s:%d", self.name, *self._peer)


__all__ = [
    "DEFAULT_SERIAL_BAUD",
    "MAVLinkMessage",
    "MessageWaiter",
    "UdpPeerLock",
    "open_mavlink2",
    "parse_connection",
]
