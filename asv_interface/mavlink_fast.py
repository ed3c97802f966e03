"""Pre-built MAVLink 2 frame encoders for hot, fixed-layout messages (issue 12).

pymavlink packs a message by building a message object, a header object, a bytearray and
three ``struct.pack`` calls per frame. :class:`FrameEncoder` writes the same bytes from the
field values with one pre-compiled ``struct.Struct`` for the payload and one for the header:
the payload is packed in pymavlink's wire order (``ordered_fieldnames``), trailing zero
bytes are stripped (MAVLink 2, as pymavlink does), and the CRC is pymavlink's own
CRC-16/MCRF4XX over header + payload + the message's CRC_EXTRA. Unsigned frames only: a
link that signs packs through pymavlink (the signature's timestamp and key stay there).
tests/test_mavlink_fast.py checks byte identity against pymavlink's ``pack``. Serves
whoever sends these messages (the ground station; the simulator may use it too).
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_MAGIC_V2 = 253


_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)  # pymavlink's compiled CRC (fastcrc), if any


def _crc16(data: bytes) -> int:
    """pymavlink's CRC-16/MCRF4XX of ``data`` (its compiled one when it has it)."""
    if _MCRF4XX is not None:
        return int(_MCRF4XX(data, 0xFFFF))
    return int(mavlink2.x25crc(data).crc)


class FrameEncoder:
    """Unsigned MAVLink 2 frames of one message type, byte-identical to pymavlink's pack.

    >>> enc = FrameEncoder(mavlink2.MAVLink_manual_control_message)
    >>> mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    >>> ref = mav.manual_control_encode(3, 0, 0, 530, 0, 0).pack(mav)
    >>> enc.frame(0, 255, 190, enc.fields(target=3, z=530)) == ref
    True
    """

    def __init__(self, msg_cls: Any) -> None:
        if any(n for n in msg_cls.array_lengths):
            raise ValueError(f"{msg_cls.msgname}: array fields are not supported")
        self.msg_cls = msg_cls
        self.msg_id = int(msg_cls.id)
        self._payload = struct.Struct(msg_cls.unpacker.format)
        self._crc_extra = bytes([msg_cls.crc_extra])
        self._order = tuple(msg_cls.ordered_fieldnames)

    def fields(self, **values: Any) -> tuple[Any, ...]:
        """The payload values in wire order (every field not given: 0)."""
        unknown = set(values) - set(self._order)
        if unknown:
            raise ValueError(f"{self.msg_cls.msgname}: unknown fields {sorted(unknown)}")
        return tuple(values.get(name, 0) for name in self._order)

    def frame(self, seq: int, src_system: int, src_component: int,
              ordered_values: tuple[Any, ...]) -> bytes:
        """One frame: ``ordered_values`` in wire order (:meth:`fields` gives it)."""
        payload = self._payload.pack(*ordered_values).rstrip(b"\0")
        if not payload:  # pymavlink keeps at least one byte
            payload = b"\0"
        msg_id = self.msg_id
        header = _HEADER.pack(_MAGIC_V2, len(payload), 0, 0, seq, src_system, src_component,
                              msg_id & 0xFFFF, msg_id >> 16)
        body = header + payload
        crc = _crc16(body[1:] + self._crc_extra)
        return body + struct.pack("<H", crc)


class FrameDecoder:
    """pymavlink's ``parse_buffer`` for the common case, for a few fixed-layout types: a
    datagram that is exactly one unsigned MAVLink 2 frame of one of them, with a valid
    CRC, arriving at a codec with nothing buffered, no signing key and no callback.

    :meth:`decode` returns the message pymavlink would return (same class, fields,
    header, ``_msgbuf``/``_payload``/``_crc``, and the codec's counters advanced as
    ``parse_buffer`` advances them), or None: anything else, a bad CRC included, is
    not decided here; the caller hands the datagram to the codec's own ``parse_buffer``,
    which decides it exactly as before.

    >>> mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    >>> frame = mav.attitude_encode(5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.5).pack(mav)
    >>> dec = FrameDecoder([mavlink2.MAVLink_attitude_message])
    >>> rx = mavlink2.MAVLink(None)
    >>> m = dec.decode(rx, frame)
    >>> m.get_type(), m.time_boot_ms, m.get_srcSystem(), rx.total_packets_received
    ('ATTITUDE', 5, 1, 1)
    >>> dec.decode(rx, frame[:-1] + bytes([frame[-1] ^ 1])) is None  # bad CRC: not here
    True
    """

    def __init__(self, msg_classes: list[Any]) -> None:
        self._types: dict[int, tuple[Any, struct.Struct, bytes, tuple[int, ...]]] = {}
        for cls in msg_classes:
            if sum(cls.lengths) != len(cls.lengths) or "s" in cls.unpacker.format:
                raise ValueError(f"{cls.msgname}: array or char fields are not supported")
            self._types[int(cls.id)] = (cls, struct.Struct(cls.unpacker.format),
                                        bytes([cls.crc_extra]), tuple(cls.orders))

    def decode(self, mav: Any, data: Any) -> Any:
        n = len(data)
        if n < 12 or data[0] != _MAGIC_V2 or data[2] != 0 or n != data[1] + 12:
            return None
        if (_MCRF4XX is None or mavlink2.MAVLINK_IGNORE_CRC or mav.callback is not None
                or mav.signing.secret_key is not None or len(mav.buf) != mav.buf_index):
            return None
        spec = self._types.get(data[7] | (data[8] << 8) | (data[9] << 16))
        if spec is None:
            return None
        cls, unpacker, crc_extra, orders = spec
        msgbuf = bytearray(data)
        crc = msgbuf[-2] | (msgbuf[-1] << 8)
        if _MCRF4XX(bytes(msgbuf[1:-2]) + crc_extra, 0xFFFF) != crc:
            return None
        mlen = msgbuf[1]
        size = unpacker.size
        payload = bytes(msgbuf[10:10 + min(mlen, size)])
        if mlen < size:
            payload += bytes(size - mlen)
        t = unpacker.unpack(payload)
        m = cls(*[t[i] for i in orders])
        m._signed = False
        m._msgbuf = msgbuf
        m._payload = msgbuf[6:-2]
        m._crc = crc
        m._header = mavlink2.MAVLink_header(cls.id, 0, msgbuf[3], mlen, msgbuf[4], msgbuf[5],
                                            msgbuf[6])
        # what parse_buffer leaves behind after one whole frame
        mav.total_bytes_received += n
        mav.total_packets_received += 1
        mav.expected_length = mavlink2.HEADER_LEN_V2 + 2
        mav.have_prefix_error = False
        if mav.buf_index != 0:
            mav.buf = bytearray()
            mav.buf_index = 0
        if hasattr(mav, "_verdict"):  # asv_interface.signing.SecureMAVLink's decode
            mav._verdict = "unsigned"
        return m


#: the ground station's per-tick commands
MANUAL_CONTROL = FrameEncoder(mavlink2.MAVLink_manual_control_message)
SET_POSITION_TARGET_LOCAL_NED = FrameEncoder(
    mavlink2.MAVLink_set_position_target_local_ned_message)

#: the ground station's hot inbound telemetry
TELEMETRY_DECODER = FrameDecoder([
    mavlink2.MAVLink_global_position_int_message, mavlink2.MAVLink_attitude_message,
    mavlink2.MAVLink_local_position_ned_message, mavlink2.MAVLink_heartbeat_message,
])

__all__ = ["MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED", "TELEMETRY_DECODER",
           "FrameDecoder", "FrameEncoder"]
