"""Pre-built MAVLink 2 frame encoders and a decoder for hot, fixed-layout messages (issue 12).

One module for both ends of the link: the ground station packs its per-tick commands
(MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED) and decodes its hot telemetry here; the
simulator packs that telemetry (GLOBAL_POSITION_INT, ATTITUDE, LOCAL_POSITION_NED,
HEARTBEAT, VFR_HUD) here.

pymavlink packs a message by building a message object, a header object, a bytearray and
two CRC objects per frame (~7 us a frame). :class:`FramePacker` holds one message type's
pre-built :class:`struct.Struct` and CRC extra and writes the same bytes straight from the
field values: the payload in wire order (``ordered_fieldnames``), MAVLink 2's trailing zero
bytes stripped (at least one kept, as pymavlink does), the header, the CRC-16/MCRF4XX
(pymavlink's own, compiled when ``fastcrc`` is installed) over header + payload + the
CRC extra, and, when the codec signs, the 13-byte signature exactly as pymavlink's
``sign_packet`` makes it (link id, 48-bit timestamp, SHA-256 over key + frame; the codec's
timestamp then advances by one). tests/test_mavlink_fast.py and tests/test_sim_frames.py
check byte identity against pymavlink's ``pack`` (random fields, every sequence number,
signed and unsigned). Packing neither increments the sequence number nor sends.
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGNATURE_HEAD = struct.Struct("<BQ")
_MAGIC_V2 = 253
_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED


_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)  # pymavlink's compiled CRC (fastcrc), if any


def _crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` continuing from ``crc`` (pymavlink's own, compiled when
    ``fastcrc`` is installed).

    >>> hex(_crc16(b"456789", _crc16(b"123")))
    '0x6f91'
    """
    if _MCRF4XX is not None:
        return int(_MCRF4XX(data, crc))
    c = mavlink2.x25crc()
    c.crc = crc
    c.accumulate(data)
    return int(c.crc)


class FramePacker:
    """The frames of one MAVLink message type (a pymavlink message class without arrays).

    >>> mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    >>> p = FramePacker(mavlink2.MAVLink_attitude_message)
    >>> ref = mav.attitude_encode(1500, 0.0, 0.0, 1.25, 0.0, 0.0, -0.5).pack(mav)
    >>> p.pack(mav, (1500, 0.0, 0.0, 1.25, 0.0, 0.0, -0.5)) == ref
    True
    >>> enc = FramePacker(mavlink2.MAVLink_manual_control_message)
    >>> mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    >>> ref = mav.manual_control_encode(3, 0, 0, 530, 0, 0).pack(mav)
    >>> enc.frame(0, 255, 190, enc.fields(target=3, z=530)) == ref
    True
    """

    __slots__ = ("crc_extra", "encode_name", "msg_id", "msgname", "_id_low", "_id_high",
                 "_names", "_order", "_payload")

    def __init__(self, cls: Any) -> None:
        if any(cls.array_lengths):
            raise ValueError(f"{cls.msgname}: array fields are not supported")
        self.msg_id = int(cls.id)
        self._id_low, self._id_high = self.msg_id & 0xFFFF, self.msg_id >> 16
        self.msgname = str(cls.msgname)
        self.encode_name = self.msgname.lower() + "_encode"  # pymavlink's MAVLink method
        self.crc_extra = bytes([int(cls.crc_extra)])
        self._payload = struct.Struct(cls.unpacker.format)
        self._names = tuple(cls.ordered_fieldnames)
        names = list(cls.fieldnames)
        order = tuple(names.index(f) for f in cls.ordered_fieldnames)
        self._order: tuple[int, ...] | None = None if order == tuple(range(len(names))) else order

    def fields(self, **values: Any) -> tuple[Any, ...]:
        """The payload values in wire order (every field not given: 0), for :meth:`frame`."""
        unknown = set(values) - set(self._names)
        if unknown:
            raise ValueError(f"{self.msgname}: unknown fields {sorted(unknown)}")
        return tuple(values.get(name, 0) for name in self._names)

    def frame(self, seq: int, src_system: int, src_component: int,
              ordered_values: tuple[Any, ...]) -> bytes:
        """One unsigned frame of ``ordered_values`` in wire order (:meth:`fields` gives it)."""
        return self._frame(ordered_values, seq, src_system, src_component, None)

    def pack(self, mav: Any, values: tuple[Any, ...]) -> bytes:
        """``values`` (in the order of the message's ``*_encode`` arguments) as the frame
        ``mav`` would pack now (its ``seq``, ids and signing)."""
        if self._order is not None:
            values = tuple(values[k] for k in self._order)
        signing = mav.signing
        return self._frame(values, mav.seq, mav.srcSystem, mav.srcComponent,
                           signing if signing.sign_outgoing else None)

    def _frame(self, wire_values: tuple[Any, ...], seq: int, src_system: int,
               src_component: int, signing: Any) -> bytes:
        payload = self._payload.pack(*wire_values).rstrip(b"\x00") or b"\x00"
        frame = _HEADER.pack(_MAGIC_V2, len(payload), _IFLAG_SIGNED if signing else 0, 0,
                             seq, src_system, src_component, self._id_low,
                             self._id_high) + payload
        # one CRC pass over header (without the magic) + payload + CRC extra: the same
        # value as three passes (the CRC runs on over the bytes)
        frame += _CRC.pack(_crc16(frame[1:] + self.crc_extra))
        if signing is None:
            return frame
        frame += _SIGNATURE_HEAD.pack(signing.link_id, signing.timestamp)[:7]
        frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
        signing.timestamp += 1
        return frame


class FastMessage:
    """A message ready to pack: a :class:`FramePacker` and its field values (it packs like a
    pymavlink message: ``pack(mav)``, ``_type``, ``get_type()``)."""

    __slots__ = ("packer", "values")

    def __init__(self, packer: FramePacker, values: tuple[Any, ...]) -> None:
        self.packer = packer
        self.values = values

    @property
    def _type(self) -> str:
        return self.packer.msgname

    def get_type(self) -> str:
        return self.packer.msgname

    def pack(self, mav: Any) -> bytes:
        return self.packer.pack(mav, self.values)


_new_object = object.__new__
_Header = mavlink2.MAVLink_header


def _instance_template(cls: Any) -> dict[str, Any]:
    """The ``__dict__`` of a ``cls`` message as pymavlink's ``decode`` leaves it (every
    field 0, not signed): its keys in their order, for :meth:`FrameDecoder.decode`.

    >>> list(_instance_template(mavlink2.MAVLink_attitude_message))[:3]
    ['_header', '_payload', '_msgbuf']
    """
    m = cls(*([0] * len(cls.fieldnames)))
    m._signed = False
    m._msgbuf = bytearray()
    m._payload = b""
    m._crc = 0
    m._header = _Header(cls.id)
    return dict(vars(m))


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
        self._types: dict[int, tuple[Any, struct.Struct, bytes, tuple[int, ...] | None,
                                     tuple[str, ...], dict[str, Any]]] = {}
        for cls in msg_classes:
            if sum(cls.lengths) != len(cls.lengths) or "s" in cls.unpacker.format:
                raise ValueError(f"{cls.msgname}: array or char fields are not supported")
            orders = tuple(cls.orders)
            self._types[int(cls.id)] = (
                cls, struct.Struct(cls.unpacker.format), bytes([cls.crc_extra]),
                None if orders == tuple(range(len(orders))) else orders,
                tuple(cls.fieldnames), _instance_template(cls))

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
        cls, unpacker, crc_extra, orders, names, template = spec
        crc = data[-2] | (data[-1] << 8)
        # the CRC over header (without the magic) + payload, continued over the CRC extra
        if _MCRF4XX(crc_extra, _MCRF4XX(data[1:-2], 0xFFFF)) != crc:
            return None
        msgbuf = bytearray(data)
        mlen = msgbuf[1]
        size = unpacker.size
        if mlen >= size:
            t = unpacker.unpack_from(msgbuf, 10)
        else:  # MAVLink 2's trailing zeros, stripped by the sender
            t = unpacker.unpack(bytes(msgbuf[10:10 + mlen]) + bytes(size - mlen))
        # the message as cls(*fields) + what pymavlink's decode sets, built as its
        # __dict__ at once (the same keys in the same order: _instance_template)
        attrs = template.copy()
        attrs.update(zip(names, t if orders is None else [t[i] for i in orders], strict=True))
        attrs["_msgbuf"] = msgbuf
        attrs["_payload"] = msgbuf[6:-2]
        attrs["_crc"] = crc
        header = _new_object(_Header)
        header.__dict__ = {"mlen": mlen, "seq": msgbuf[4], "srcSystem": msgbuf[5],
                           "srcComponent": msgbuf[6], "msgId": cls.id, "incompat_flags": 0,
                           "compat_flags": msgbuf[3]}
        attrs["_header"] = header
        m = _new_object(cls)
        m.__dict__ = attrs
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
MANUAL_CONTROL = FramePacker(mavlink2.MAVLink_manual_control_message)
SET_POSITION_TARGET_LOCAL_NED = FramePacker(
    mavlink2.MAVLink_set_position_target_local_ned_message)

#: the simulator's hot telemetry
GLOBAL_POSITION_INT = FramePacker(mavlink2.MAVLink_global_position_int_message)
ATTITUDE = FramePacker(mavlink2.MAVLink_attitude_message)
LOCAL_POSITION_NED = FramePacker(mavlink2.MAVLink_local_position_ned_message)
HEARTBEAT = FramePacker(mavlink2.MAVLink_heartbeat_message)
VFR_HUD = FramePacker(mavlink2.MAVLink_vfr_hud_message)

#: the ground station's hot inbound telemetry
TELEMETRY_DECODER = FrameDecoder([
    mavlink2.MAVLink_global_position_int_message, mavlink2.MAVLink_attitude_message,
    mavlink2.MAVLink_local_position_ned_message, mavlink2.MAVLink_heartbeat_message,
])

__all__ = ["ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "LOCAL_POSITION_NED",
           "MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED", "TELEMETRY_DECODER", "VFR_HUD",
           "FastMessage", "FrameDecoder", "FramePacker"]
