"""The receive side of a UDP :class:`gcs.link.VesselLink`: draining its socket (issue 12).

:func:`drain_udp` reads a link's pending datagrams with ``recvfrom_into`` into the link's
own buffer (at most :data:`DRAIN_MAX` per readable event, fairness between links) and
dispatches what they carry, exactly as the link's general path
(:meth:`gcs.link.VesselLink._dispatch`) would.

**The common case in one pass.** A datagram that is one whole unsigned MAVLink 2 frame of
a type :data:`asv_interface.mavlink_fast.TELEMETRY_DECODER` decodes (GLOBAL_POSITION_INT,
ATTITUDE, LOCAL_POSITION_NED, HEARTBEAT), from the link's own target system, with a valid
CRC, on a link that is locked onto its peer, has heard from the vehicle within
``reconnect_silence_s`` and has no waiter, at a codec with no signing key, no callback and
nothing buffered, is checked on its header bytes, built into the message pymavlink would
build (:meth:`FrameDecoder.build`) and handed to the telemetry cache and the listeners
here, without the general path's per-message calls. It does what the general path does
for such a message, in the same order (sequence bookkeeping, counters, cache, listeners).

**Everything else takes the general path, unchanged**: a bad CRC, another system's sysid,
a signing link (every frame: its signature is checked by its codec), a frame of any other
type, a datagram of several frames or part of one, the first message and the first after a
silence (the connect listeners), a link still to lock onto its peer, a waiter registered.
Those are decided exactly as before (tests/test_link_rx_fast.py holds the two paths to the
same outcome on random and mutated frames).
"""

from __future__ import annotations

import errno
import logging
import time
from typing import TYPE_CHECKING, Any

from asv_interface.mavlink_fast import _MCRF4XX, TELEMETRY_DECODER, codec_takes_fast

if TYPE_CHECKING:
    from gcs.link import VesselLink

log = logging.getLogger("gcs.link")

DRAIN_MAX = 64  # datagrams (or generic messages) per readable event: fairness between links
_RETRY = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED)
_SPECS = TELEMETRY_DECODER.specs
_MAGIC_V2 = 253


def drain_udp(link: VesselLink) -> None:
    """Read and dispatch what ``link``'s socket holds (module docstring)."""
    conn = link._conn
    sock, mav, udp = conn.port, conn.mav, link._udp
    buf, view, accept = link._rxbuf, link._rxview, udp.accept
    sysid, specs = link.target_sysid, _SPECS
    monotonic, telemetry, last_seq = time.monotonic, link.telemetry, link._last_seq
    silence_s = link.reconnect_silence_s
    # what the common case needs of the codec and the link; changed only by the general
    # path (read again after it), but for the waiters (any thread: read per message)
    clean = _takes_fast(link, mav)
    last_rx = link._last_rx
    connected = udp.connected and udp.locked  # every datagram is the peer's
    recv_into, recvfrom_into = sock.recv_into, sock.recvfrom_into
    for _ in range(DRAIN_MAX):
        try:
            if connected:
                n = recv_into(buf)
            else:
                n, addr = recvfrom_into(buf)
                if not accept(addr):
                    continue
        except OSError as exc:
            if exc.errno not in _RETRY:
                log.debug("%s: receive error: %s", link.name, exc)
            return
        if (clean and n >= 12 and buf[0] == _MAGIC_V2 and buf[2] == 0 and n == buf[1] + 12
                and buf[5] == sysid and buf[9] == 0 and buf[8] == 0
                and (spec := specs.get(buf[7])) is not None and not link._waiters):
            crc = buf[n - 2] | (buf[n - 1] << 8)
            now = monotonic()
            if (last_rx is not None and now - last_rx <= silence_s
                    and _MCRF4XX(spec[2], _MCRF4XX(view[1:n - 2], 0xFFFF)) == crc):
                try:
                    msg = spec[6](mav, buf[:n], crc)  # FrameDecoder.build
                    # VesselLink._dispatch of it: no reconnect, locked, no waiter
                    link._last_rx = last_rx = now
                    comp, seq = buf[6], buf[4]
                    last = last_seq.get(comp)
                    if last is not None:
                        gap = (seq - (last + 1)) % 256
                        if 0 < gap < 128:  # larger: duplicate/reordered packet
                            link._lost += gap
                    last_seq[comp] = seq
                    link._rx += 1
                    if telemetry.update_typed(spec[7], msg, now):
                        for cb in link._listeners:
                            try:
                                cb(msg)
                            except Exception:
                                log.exception("%s: listener failed", link.name)
                except Exception:
                    log.exception("%s: dispatching a datagram failed", link.name)
                continue
        _general(link, mav, view[:n])
        clean = _takes_fast(link, mav)
        last_rx = link._last_rx


def _takes_fast(link: VesselLink, mav: Any) -> bool:
    """The codec's and the link's part of the common case: nothing buffered, no signing
    key, no callback; locked onto the peer."""
    return codec_takes_fast(mav) and len(mav.buf) == mav.buf_index and link._udp.locked


def _general(link: VesselLink, mav: Any, data: Any) -> None:
    """One datagram through the general path: the fast decoder (which decides nothing
    it does not take) or pymavlink's parser, then :meth:`VesselLink._dispatch_one`."""
    try:
        # one unsigned frame of a hot telemetry type: decoded as pymavlink would;
        # everything else (and every signing link) through pymavlink's parser
        msg = TELEMETRY_DECODER.decode(mav, data)
        if msg is not None:
            link._dispatch_one(msg, time.monotonic())
            return
        msgs = mav.parse_buffer(data)
    except Exception:
        log.exception("%s: parsing a datagram failed", link.name)
        return
    if msgs:
        now = time.monotonic()
        for msg in msgs:
            link._dispatch_one(msg, now)


__all__ = ["DRAIN_MAX", "drain_udp"]
