"""MAVLink 2 frames of the simulator's hot telemetry, packed without pymavlink's objects.

pymavlink packs a message by building a message object, a header object, a bytearray and
two CRC objects (~7 us a frame on this machine, most of the simulator's per-message cost
after the physics). :class:`FramePacker` holds one message type's pre-built
:class:`struct.Struct` and CRC extra and packs the same bytes straight from the field
values: the payload in wire order, MAVLink 2's trailing zeros stripped (at least one byte
kept), the header with the codec's sequence number and system / component ids, the
CRC-16/MCRF4XX over header and payload plus the CRC extra, and, when the codec signs, the
13-byte signature exactly as pymavlink's ``sign_packet`` makes it (link id, 48-bit
timestamp, SHA-256 over key + frame; the codec's timestamp then advances by one).
``tests/test_sim_frames.py`` proves the bytes identical to pymavlink's ``pack`` (random
fields, every sequence number, signed and unsigned).

:class:`FastMessage` is what :meth:`vehicle_sim.mavlink_telemetry.TelemetryEncoder.message`
hands the endpoint for these types: it packs like a pymavlink message (``pack(mav)``,
``_type``, ``get_type()``), so :mod:`vehicle_sim.mavlink_endpoint` sends either kind.
Only message types without array fields, all fields given, MAVLink 2 only. Like
pymavlink's ``pack``, packing neither increments the sequence number (the endpoint does)
nor sends.
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

M = mavlink2
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGNATURE_HEAD = struct.Struct("<BQ")
_STX_V2 = 253
_IFLAG_SIGNED = M.MAVLINK_IFLAG_SIGNED


_MCRF4XX = getattr(M, "mcrf4xx", None)  # fastcrc's, as pymavlink found it (None: pure Python)


def _crc16(data: bytes, crc: int) -> int:
    """CRC-16/MCRF4XX of ``data`` continuing from ``crc`` (pymavlink's own, compiled when
    ``fastcrc`` is installed).

    >>> hex(_crc16(b"456789", _crc16(b"123", 0xFFFF)))
    '0x6f91'
    """
    if _MCRF4XX is not None:
        return int(_MCRF4XX(data, crc))
    c = M.x25crc()
    c.crc = crc
    c.accumulate(data)
    return int(c.crc)


class FramePacker:
    """The frames of one MAVLink message type (a pymavlink message class without arrays).

    >>> mav = M.MAVLink(None, srcSystem=7, srcComponent=1)
    >>> p = FramePacker(M.MAVLink_attitude_message)
    >>> ref = mav.attitude_encode(1500, 0.0, 0.0, 1.25, 0.0, 0.0, -0.5).pack(mav)
    >>> p.pack(mav, (1500, 0.0, 0.0, 1.25, 0.0, 0.0, -0.5)) == ref
    True
    """

    __slots__ = ("crc_extra", "encode_name", "msg_id", "msgname", "_order", "_payload")

    def __init__(self, cls: Any) -> None:
        if any(cls.array_lengths):
            raise ValueError(f"{cls.msgname}: array fields are not supported")
        self.msg_id = int(cls.id)
        self.msgname = str(cls.msgname)
        self.encode_name = self.msgname.lower() + "_encode"  # pymavlink's MAVLink method
        self.crc_extra = bytes([int(cls.crc_extra)])
        self._payload = struct.Struct(cls.unpacker.format)
        names = list(cls.fieldnames)
        order = tuple(names.index(f) for f in cls.ordered_fieldnames)
        self._order: tuple[int, ...] | None = None if order == tuple(range(len(names))) else order

    def pack(self, mav: Any, values: tuple[Any, ...]) -> bytes:
        """``values`` (in the order of the message's ``*_encode`` arguments) as the frame
        ``mav`` would pack now (its ``seq``, ids and signing)."""
        if self._order is not None:
            values = tuple(values[k] for k in self._order)
        payload = self._payload.pack(*values).rstrip(b"\x00") or b"\x00"
        signing = mav.signing
        signed = bool(signing.sign_outgoing)
        mid = self.msg_id
        header = _HEADER.pack(_STX_V2, len(payload), _IFLAG_SIGNED if signed else 0, 0,
                              mav.seq, mav.srcSystem, mav.srcComponent, mid & 0xFFFF, mid >> 16)
        crc = _crc16(self.crc_extra, _crc16(payload, _crc16(header[1:], 0xFFFF)))
        frame = header + payload + _CRC.pack(crc)
        if not signed:
            return frame
        frame += _SIGNATURE_HEAD.pack(signing.link_id, signing.timestamp)[:7]
        frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
        signing.timestamp += 1
        return frame


class FastMessage:
    """A message ready to pack: a :class:`FramePacker` and its field values."""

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


GLOBAL_POSITION_INT = FramePacker(M.MAVLink_global_position_int_message)
ATTITUDE = FramePacker(M.MAVLink_attitude_message)
LOCAL_POSITION_NED = FramePacker(M.MAVLink_local_position_ned_message)
HEARTBEAT = FramePacker(M.MAVLink_heartbeat_message)
VFR_HUD = FramePacker(M.MAVLink_vfr_hud_message)

__all__ = ["ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "LOCAL_POSITION_NED", "VFR_HUD",
           "FastMessage", "FramePacker"]
