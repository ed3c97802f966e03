"""Checks for the addresses a config names: MAVLink connection strings, hosts, Zenoh
endpoints. Pure string checks (no I/O), so a bad value is caught when the config loads
and reported with its field name, instead of surfacing later as a socket traceback.
"""

from __future__ import annotations

import ipaddress
import re

_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
    r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
#: pymavlink prefixes that take host:port
MAVLINK_NET_PREFIXES = ("udpout", "udpin", "udp", "udpbcast", "tcp", "tcpin")
_SERIAL = re.compile(r"^(/dev/\S+|COM\d+|\\\\\.\\COM\d+)$")
ZENOH_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
LOOPBACK_NAMES = ("localhost",)


def check_host(host: str) -> str:
    """``host`` if it is an IP literal or a syntactically valid host name, else ValueError.

    >>> check_host("127.0.0.1"), check_host("boat-1.local")
    ('127.0.0.1', 'boat-1.local')
    >>> check_host("127.0.0.1:80")
    Traceback (most recent call last):
    ...
    ValueError: '127.0.0.1:80' is not an IP address or host name
    """
    h = host.strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    try:
        ipaddress.ip_address(h)
        return host
    except ValueError:
        pass
    if not _HOSTNAME.match(h) or h.replace(".", "").isdigit():
        raise ValueError(f"{host!r} is not an IP address or host name")
    return host


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``.

    >>> is_loopback("127.0.0.1"), is_loopback("0.0.0.0"), is_loopback("localhost")
    (True, False, True)
    """
    h = host.strip().strip("[]")
    if h.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def split_host_port(addr: str, *, allow_zero: bool = False) -> tuple[str, int]:
    """``host:port`` (``[v6]:port``) -> (host, port), checked.

    >>> split_host_port("127.0.0.1:14550")
    ('127.0.0.1', 14550)
    >>> split_host_port("[::1]:7447")
    ('::1', 7447)
    """
    if addr.startswith("["):
        host, sep, port_s = addr[1:].partition("]:")
    else:
        host, sep, port_s = addr.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{addr!r}: expected host:port")
    check_host(host)
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"{addr!r}: port {port_s!r} is not an integer") from None
    if not (0 if allow_zero else 1) <= port <= 65535:
        raise ValueError(f"{addr!r}: port must be in {0 if allow_zero else 1}..65535")
    return host, port


def check_mavlink_connection(connection: str) -> str:
    """A MAVProxy-style connection string, checked (ValueError says what is wrong).

    >>> check_mavlink_connection("udpout:127.0.0.1:14550")
    'udpout:127.0.0.1:14550'
    >>> check_mavlink_connection("/dev/ttyUSB0,57600")
    '/dev/ttyUSB0,57600'
    >>> check_mavlink_connection("bogus")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: 'bogus': not a connection (udpout:HOST:PORT, ...)
    """
    s = connection.strip()
    if not s:
        raise ValueError("empty connection string")
    prefix, sep, rest = s.partition(":")
    if sep and prefix in MAVLINK_NET_PREFIXES:
        split_host_port(rest, allow_zero=prefix in ("udpin", "udp", "tcpin"))
        return connection
    device, comma, baud = s.partition(",")
    if _SERIAL.match(device):
        if comma and (not baud.isdigit() or not 0 < int(baud) <= 10_000_000):
            raise ValueError(f"{connection!r}: baud rate {baud!r} is not a positive integer")
        return connection
    raise ValueError(f"{connection!r}: not a connection (udpout:HOST:PORT, udpin:HOST:PORT, "
                     "tcp:HOST:PORT, or a serial device /dev/...[,BAUD])")


def udpin_address(connection: str) -> tuple[str, int] | None:
    """(host, port) a ``udpin:`` / ``udp:`` connection binds, else None."""
    prefix, sep, rest = connection.strip().partition(":")
    if sep and prefix in ("udpin", "udp"):
        host, port = split_host_port(rest, allow_zero=True)
        return (host, port) if port else None
    return None


def check_zenoh_endpoint(endpoint: str) -> tuple[str, str]:
    """A Zenoh endpoint ``proto/address[#config]`` -> (proto, host), checked.

    >>> check_zenoh_endpoint("tcp/127.0.0.1:7447")
    ('tcp', '127.0.0.1')
    >>> check_zenoh_endpoint("127.0.0.1:7447")
    Traceback (most recent call last):
    ...
    ValueError: '127.0.0.1:7447': expected PROTOCOL/HOST:PORT (e.g. tcp/127.0.0.1:7447)
    """
    proto, sep, rest = endpoint.partition("/")
    if not sep or not rest:
        raise ValueError(f"{endpoint!r}: expected PROTOCOL/HOST:PORT (e.g. tcp/127.0.0.1:7447)")
    if proto not in ZENOH_PROTOCOLS:
        raise ValueError(f"{endpoint!r}: protocol {proto!r} not one of {list(ZENOH_PROTOCOLS)}")
    if proto == "unixsock-stream":
        return proto, "localhost"
    addr = rest.split("#", 1)[0]
    host, _port = split_host_port(addr, allow_zero=True)
    return proto, host
