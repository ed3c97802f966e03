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
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGNATURE_HEAD = struct.Struct("<BQ")
_MAGIC_V2 = 253
_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED


_MCRF4XX: Any = getattr(mavlink2, "mcrf4xx", None)  # pymavlink's compiled CRC (fastcrc), if any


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
_EXPECTED_LENGTH = mavlink2.HEADER_LEN_V2 + 2
#: (class, payload struct, CRC extra, field order or None, field names, instance
#: template, builder: _message_builder, the type's name: ``get_type()``)
DecodeSpec = tuple[Any, struct.Struct, bytes, tuple[int, ...] | None, tuple[str, ...],
                   dict[str, Any], Callable[[Any, bytearray, int], Any], str]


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
        #: message id -> (class, payload struct, CRC extra, field order or None, field
        #: names, instance template): the types decoded here
        self.specs: dict[int, DecodeSpec] = {}
        for cls in msg_classes:
            if sum(cls.lengths) != len(cls.lengths) or "s" in cls.unpacker.format:
                raise ValueError(f"{cls.msgname}: array or char fields are not supported")
            orders = tuple(cls.orders)
            self.specs[int(cls.id)] = (
                cls, struct.Struct(cls.unpacker.format), bytes([cls.crc_extra]),
                None if orders == tuple(range(len(orders))) else orders,
                tuple(cls.fieldnames), _instance_template(cls), _message_builder(cls),
                str(cls.msgname))

    def decode(self, mav: Any, data: Any) -> Any:
        n = len(data)
        if n < 12 or data[0] != _MAGIC_V2 or data[2] != 0 or n != data[1] + 12:
            return None
        if not codec_takes_fast(mav) or len(mav.buf) != mav.buf_index:
            return None
        spec = self.specs.get(data[7] | (data[8] << 8) | (data[9] << 16))
        if spec is None:
            return None
        crc = data[-2] | (data[-1] << 8)
        # the CRC over header (without the magic) + payload, continued over the CRC extra
        if _MCRF4XX(spec[2], _MCRF4XX(data[1:-2], 0xFFFF)) != crc:
            return None
        return self.build(mav, spec, bytearray(data), n, crc)

    @staticmethod
    def build(mav: Any, spec: DecodeSpec, msgbuf: bytearray, n: int, crc: int) -> Any:
        """The message of ``msgbuf`` (``n`` bytes, the message keeps it: one whole unsigned
        MAVLink 2 frame of ``spec``'s type whose CRC ``crc`` the caller has checked,
        arriving at a codec for which :func:`codec_takes_fast` holds and nothing is
        buffered), as :meth:`decode` returns it, the codec's counters advanced as
        ``parse_buffer`` advances them."""
        return spec[6](mav, msgbuf, crc)


def _message_builder(cls: Any) -> Callable[[Any, bytearray, int], Any]:
    """``make(mav, msgbuf, crc)``: :meth:`FrameDecoder.build` of a ``cls`` message: the
    message of the whole frame ``msgbuf`` (its CRC ``crc`` checked) as pymavlink's
    ``decode`` leaves it (the same class, the same attributes with the same values set in
    the same order: :func:`_instance_template`, and a header with its attributes in
    ``MAVLink_header.__init__``'s order), and the codec ``mav``'s counters and state as
    ``parse_buffer`` leaves them after one whole frame.

    Generated per message type (one straight-line function: the payload unpacked into
    locals, each attribute set by name) because an object whose attributes are set one by
    one keeps them in its class's shared-key table, with no dictionary of its own to
    allocate, fill and later free, where a ``__dict__`` assigned at once is a full dict per
    message (at 240 vessels ~11 000 messages a second, in memory gone cold since the tick
    before; the readers' attribute loads are faster on shared keys too).

    >>> make = _message_builder(mavlink2.MAVLink_attitude_message)
    >>> mav = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
    >>> frame = bytearray(mav.attitude_encode(7, 0.0, 0.5, 1.0, 0.0, 0.0, 0.25).pack(mav))
    >>> rx = mavlink2.MAVLink(None)
    >>> m = make(rx, frame, frame[-2] | frame[-1] << 8)
    >>> m.time_boot_ms, m.pitch, m.yawspeed, m.get_srcSystem(), rx.total_packets_received
    (7, 0.5, 0.25, 3, 1)
    """
    template = _instance_template(cls)
    names = tuple(cls.fieldnames)
    orders = tuple(cls.orders)
    unpacker = struct.Struct(cls.unpacker.format)
    wire = [f"v{orders[k]}" for k in range(len(names))]  # names[k] = t[orders[k]]
    loc = ", ".join(f"v{j}" for j in range(len(names)))
    fixed = {"_header": "h", "_payload": "msgbuf[6:-2]", "_msgbuf": "msgbuf", "_crc": "crc"}
    consts: dict[str, Any] = {}
    lines = [
        "def make(mav, msgbuf, crc):",
        "    mlen = msgbuf[1]",
        "    if mlen >= SIZE:",
        f"        {loc}, = unpack_from(msgbuf, 10)",
        "    else:  # MAVLink 2's trailing zeros, stripped by the sender",
        f"        {loc}, = unpack(bytes(msgbuf[10:10 + mlen]) + bytes(SIZE - mlen))",
        "    h = new(Header)",
        "    h.mlen = mlen",
        "    h.seq = msgbuf[4]",
        "    h.srcSystem = msgbuf[5]",
        "    h.srcComponent = msgbuf[6]",
        f"    h.msgId = {int(cls.id)}",
        "    h.incompat_flags = 0",
        "    h.compat_flags = msgbuf[3]",
        "    m = new(cls)",
    ]
    for key, value in template.items():
        if key in fixed:
            expr = fixed[key]
        elif key in names:
            expr = wire[names.index(key)]
        else:  # the same value in every message (a shared list: as the class's own)
            expr = f"C{len(consts)}"
            consts[expr] = value
        lines.append(f"    m.{key} = {expr}")
    lines += [  # what parse_buffer leaves behind after one whole frame
        "    mav.total_bytes_received += len(msgbuf)",
        "    mav.total_packets_received += 1",
        "    mav.expected_length = EXPECTED_LENGTH",
        "    mav.have_prefix_error = False",
        "    if mav.buf_index != 0:",
        "        mav.buf = bytearray()",
        "        mav.buf_index = 0",
        "    if hasattr(mav, '_verdict'):  # asv_interface.signing.SecureMAVLink's decode",
        "        mav._verdict = 'unsigned'",
        "    return m",
    ]
    scope: dict[str, Any] = {"unpack_from": unpacker.unpack_from, "unpack": unpacker.unpack,
                             "SIZE": unpacker.size, "new": _new_object, "Header": _Header,
                             "cls": cls, "EXPECTED_LENGTH": _EXPECTED_LENGTH, **consts}
    exec(compile("\n".join(lines), f"<{cls.msgname} builder>", "exec"), scope)  # noqa: S102
    make: Callable[[Any, bytearray, int], Any] = scope["make"]
    return make


def codec_takes_fast(mav: Any) -> bool:
    """Whether :class:`FrameDecoder` may decode for ``mav`` (besides its buffer being
    empty): the compiled CRC is there, CRCs are checked, and the codec has no callback
    and no signing key (a signing link's every frame goes through its own checks)."""
    return (_MCRF4XX is not None and not mavlink2.MAVLINK_IGNORE_CRC and mav.callback is None
            and mav.signing.secret_key is None)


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

#: the ground station's hot inbound telemetry: the pose and heartbeat streams, and the
#: ones an ArduPilot boat sends besides (SERVO_OUTPUT_RAW, for the gripper servo, ~4 Hz;
#: SYS_STATUS and VFR_HUD ~1 Hz): 15 % of the messages at 64 vessels, a third of the receive
#: thread's time while they went through pymavlink's parser
TELEMETRY_DECODER = FrameDecoder([
    mavlink2.MAVLink_global_position_int_message, mavlink2.MAVLink_attitude_message,
    mavlink2.MAVLink_local_position_ned_message, mavlink2.MAVLink_heartbeat_message,
    mavlink2.MAVLink_servo_output_raw_message, mavlink2.MAVLink_sys_status_message,
    mavlink2.MAVLink_vfr_hud_message,
])

__all__ = ["ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "LOCAL_POSITION_NED",
           "MANUAL_CONTROL", "SET_POSITION_TARGET_LOCAL_NED", "TELEMETRY_DECODER", "VFR_HUD",
           "DecodeSpec", "FastMessage", "FrameDecoder", "FramePacker", "codec_takes_fast"]
