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


#: the ground station's per-tick commands
MANUAL_CONTROL = FrameEncoder(mavlink2.MAVLink_manual_control_message)
SET_POSITION_TARGET_LOCAL_NED = FrameEncoder(
    mavlink2.MAVLink_set_position_target_local_ned_message)

__all__ = ["MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED", "FrameEncoder"]
