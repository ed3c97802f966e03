"""gcs/link_rx.py's one-pass common case against pymavlink's path (issue 12).

Two links to the same (simulated) vehicle get the same datagrams: one drains them with
:func:`gcs.link_rx.drain_udp` (``hub_readable``), the other the way the link did before
any fast path (``recvfrom_into``, the peer check, pymavlink's ``parse_buffer``, then
``_dispatch``). Random streams of whole, paired, split, bit-flipped, truncated and garbage
datagrams, from the target system and from others, in and out of range, after a silence
or not: after every datagram both links must agree on everything the link exposes (its
stats and sequence bookkeeping, its codec's counters and buffer, the telemetry cache's
messages, counts and rejections, what the listeners and connect listeners saw).
"""

from __future__ import annotations

import dataclasses
import select
import socket
import time
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from asv_interface.frames import GeodeticOrigin
from gcs.link import VesselLink
from tests.bench_support import load_bench
from tests.test_mavlink_fast import (
    N_KINDS,
    _assert_same_message,
    _codec,
    _codec_state,
    _frames,
    f32,
    i32,
    u8,
)

pytestmark = pytest.mark.integration

_IdleHub = load_bench("gcs_msg_cost")._IdleHub
ORIGIN = GeodeticOrigin(38.9786, -76.48, 0.0)
TARGET = 7


def _reference_drain(link: VesselLink) -> None:
    """The receive path as it was before any fast decoding: pymavlink parses it all."""
    sock, mav = link._conn.port, link._conn.mav
    while True:
        try:
            n, addr = sock.recvfrom_into(link._rxbuf)
        except OSError:
            return
        if not link._udp.accept(addr):
            continue
        msgs = mav.parse_buffer(link._rxview[:n])
        for msg in msgs or ():
            link._dispatch_one(msg, time.monotonic())


def _wait_readable(link: VesselLink, timeout_s: float = 5.0) -> None:
    """Until the link's socket holds a datagram (a poll, not a sleep)."""
    select.select([link._conn.port], [], [], timeout_s)


class _Side:
    """A link, the socket playing its vehicle, and what its listeners saw."""

    def __init__(self, mode: str) -> None:
        self.sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink.bind(("127.0.0.1", 0))
        self.sink.setblocking(False)
        if mode == "udpout":
            conn = f"udpout:127.0.0.1:{self.sink.getsockname()[1]}"
        else:
            conn = "udpin:127.0.0.1:0"
        self.link = VesselLink(conn, target_sysid=TARGET, hub=_IdleHub(), world_origin=ORIGIN)
        self.addr = self.link._conn.port.getsockname()
        self.seen: list[Any] = []
        self.connects: list[bool] = []
        self.link.add_listener(self.seen.append)
        self.link.add_connect_listener(self.connects.append)

    def close(self) -> None:
        self.link.close()
        self.sink.close()


def _state(side: _Side) -> tuple:
    link = side.link
    stats = dataclasses.asdict(link.stats())
    stats.pop("seconds_since_last")
    stats["peer"] = bool(stats["peer"])  # each side's own vehicle socket
    c = link.telemetry
    return (stats, dict(link._last_seq), link._lost, link._heard.is_set(),
            _codec_state(link._conn.mav), link._conn.mav._verdict, c._messages,
            dict(c.rejected), c.last_rejection, len(side.seen), side.connects,
            [getattr(c, a) is None for a in ("_hb", "_gpi", "_att", "_lpn")])


def _datagram(kind: int, seq: int, sysid: int, compid: int, ints: list[int],
              floats: list[float], near: bool, shape: str, cut: int) -> bytes:
    if near and kind == 0:  # a fix near the world origin: the in-range checks run on
        ints = [ints[0], 389786000 + ints[1] % 200000, -764800000 + ints[2] % 200000,
                *ints[3:]]
    tx = _codec(seq, sysid, compid)
    frame = _frames(tx, kind, ints, floats)
    if shape == "two":
        return frame + _frames(tx, (kind + 1) % N_KINDS, ints, floats)
    if shape == "split":
        return frame[:min(cut, len(frame) - 1)]
    if shape == "flip":
        k = cut % len(frame)
        return frame[:k] + bytes([frame[k] ^ (1 << (cut % 8))]) + frame[k + 1:]
    if shape == "truncated":
        return frame[:-1 - cut % 4]
    if shape == "garbage":
        return bytes((cut * 37 + j) & 0xFF for j in range(cut + 1))
    return frame


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mode=st.sampled_from(["udpout", "udpin"]), datagrams=st.lists(st.tuples(
    st.integers(0, N_KINDS - 1), u8, st.sampled_from([TARGET, TARGET, TARGET, 8]),
    st.sampled_from([1, 1, 1, 2]), st.lists(i32, min_size=9, max_size=9),
    st.lists(f32, min_size=6, max_size=6), st.booleans(),
    st.sampled_from(["whole", "whole", "whole", "two", "split", "flip", "truncated",
                     "garbage"]),
    st.integers(0, 40), st.integers(0, 9)), min_size=1, max_size=10))
def test_fast_path_agrees_with_pymavlink(mode: str, datagrams: list) -> None:
    fast, ref = _Side(mode), _Side(mode)
    try:
        for kind, seq, sysid, compid, ints, floats, near, shape, cut, pause in datagrams:
            data = _datagram(kind, seq, sysid, compid, ints, floats, near, shape, cut)
            if pause == 0:  # a silence longer than reconnect_silence_s, on both links
                for side in (fast, ref):
                    if side.link._last_rx is not None:
                        side.link._last_rx -= 10.0
            for side in (fast, ref):
                side.sink.sendto(data, side.addr)
            for side in (fast, ref):  # loopback delivery can lag on a busy machine (CI:
                _wait_readable(side.link)  # one side drained before its datagram was in)
            fast.link.hub_readable()
            _reference_drain(ref.link)
            assert _state(fast) == _state(ref)
            for g, w in zip(fast.seen, ref.seen, strict=True):
                _assert_same_message(g, w)
            for attr in ("_hb", "_gpi", "_att", "_lpn"):
                g, w = getattr(fast.link.telemetry, attr), getattr(ref.link.telemetry, attr)
                if w is not None:
                    _assert_same_message(g, w)
    finally:
        fast.close()
        ref.close()


def test_fast_path_takes_the_common_case_and_a_signing_link_never() -> None:
    """In-range ATTITUDEs from the target on an unsigned link: the first through the
    general path (the connect listeners), the others in the drain's one pass (neither the
    general path's decoder nor pymavlink's parser); on a signing link every one goes to
    the codec's parser, which checks its signature (and drops these unsigned ones)."""
    from asv_interface.mavlink_fast import TELEMETRY_DECODER

    sides = [_Side("udpout"), _Side("udpout")]
    signer = sides[1].link
    signer._conn.mav.enable_signing(bytes(range(32)), link_id=0)
    calls: list[tuple[int, str]] = []
    real_decode = TELEMETRY_DECODER.decode
    try:
        with pytest.MonkeyPatch.context() as mp:
            for k, side in enumerate(sides):
                mav = side.link._conn.mav
                real_parse = mav.parse_buffer

                def parse(data: Any, k: int = k, real_parse: Any = real_parse) -> Any:
                    calls.append((k, "parse"))
                    return real_parse(data)
                mp.setattr(mav, "parse_buffer", parse)

            def decode(mav: Any, data: Any) -> Any:
                calls.append((0 if mav is sides[0].link._conn.mav else 1, "decode"))
                return real_decode(mav, data)
            mp.setattr(TELEMETRY_DECODER, "decode", decode)
            for side in sides:
                tx = _codec(0, TARGET, 1)
                for k in range(3):
                    side.sink.sendto(tx.attitude_encode(k, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
                                     .pack(tx), side.addr)
                    side.link.hub_readable()
        unsigned, signed = sides[0].link.stats(), signer.stats()
        assert unsigned.messages_rx == 3 and len(sides[0].seen) == 3
        assert [c for c in calls if c[0] == 0] == [(0, "decode")]
        assert [c for c in calls if c[0] == 1] == [(1, "decode"), (1, "parse")] * 3
        assert signed.messages_rx == 0 and signed.rejected_unsigned == 3
    finally:
        for side in sides:
            side.close()
