"""Many unsigned MAVLink 2 frames of one message type packed in one numpy pass (issue 12).

The ground station sends one MANUAL_CONTROL or SET_POSITION_TARGET_LOCAL_NED per vessel
per tick, each on its own link with its own sequence number. :class:`BatchPacker` packs
all of a tick's frames of one type at once, byte-identical to
:class:`asv_interface.mavlink_fast.FramePacker` (and so to pymavlink's ``pack``):

- the payloads as one structured array (the message's ``struct`` layout, little-endian,
  no padding) viewed as bytes, MAVLink 2's trailing zero bytes stripped per frame (at least
  one byte kept);
- the header per frame (sequence number, source system and component per row);
- the CRC-16/MCRF4XX over header (without the magic) + payload + CRC extra through its
  linearity: for data of a fixed length ``m`` the CRC is ``c0 ^ T[0, d0] ^ T[1, d1] ^ ...``
  with ``c0`` the CRC of ``m`` zero bytes and ``T[j, v]`` the CRC of byte ``v`` alone at
  position ``j`` xor ``c0`` (GF(2)-linear in the data), the table computed once per length
  with pymavlink's CRC; a frame's CRC is then one table lookup per byte, for all frames in
  one array operation.

Signed frames are not packed here (each signature hashes its own frame and advances the
codec's timestamp: :class:`~asv_interface.mavlink_fast.FramePacker` packs them one by one).
Values must fit their fields (``struct`` would raise where numpy wraps or rounds to inf):
the callers pass bounded commands. tests/test_mavlink_batch.py checks byte identity.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.mavlink_fast import _crc16

_MAGIC_V2 = 253
_HEADER_LEN = 10
_STRUCT_CODES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
                 "q": "<i8", "Q": "<u8", "f": "<f4", "d": "<f8"}


def _crc_table(m: int) -> tuple[int, np.ndarray]:
    """``c0`` and the (m, 256) table ``T`` of the CRC over ``m`` bytes (module docstring).

    >>> c0, T = _crc_table(3)
    >>> data = bytes([7, 0, 200])
    >>> c0 ^ int(T[0, 7]) ^ int(T[1, 0]) ^ int(T[2, 200]) == _crc16(data)
    True
    """
    zeros = bytearray(m)
    c0 = _crc16(bytes(zeros))
    bits = np.zeros((m, 8), dtype=np.uint16)
    for j in range(m):
        for b in range(8):
            zeros[j] = 1 << b
            bits[j, b] = _crc16(bytes(zeros)) ^ c0
        zeros[j] = 0
    table = np.zeros((m, 256), dtype=np.uint16)
    for v in range(1, 256):
        low = v & -v
        table[:, v] = table[:, v ^ low] ^ bits[:, low.bit_length() - 1]
    return c0, table


class BatchPacker:
    """The frames of one MAVLink message type (no array fields), many at once.

    >>> from asv_interface.mavlink_fast import MANUAL_CONTROL
    >>> bp = BatchPacker(mavlink2.MAVLink_manual_control_message)
    >>> got = bp.frames([5, 6], [255, 255], [190, 190], {"z": np.array([530, -7]),
    ...                                                  "target": np.array([3, 4])})
    >>> got[1] == MANUAL_CONTROL.frame(6, 255, 190, MANUAL_CONTROL.fields(target=4, z=-7))
    True
    """

    def __init__(self, cls: Any) -> None:
        if any(cls.array_lengths):
            raise ValueError(f"{cls.msgname}: array fields are not supported")
        fmt = str(cls.unpacker.format)
        codes = fmt[1:] if fmt[0] in "<>=!@" else fmt
        names = list(cls.ordered_fieldnames)
        if len(codes) != len(names) or any(c not in _STRUCT_CODES for c in codes):
            raise ValueError(f"{cls.msgname}: format {fmt!r} is not supported")
        self.dtype = np.dtype([(n, _STRUCT_CODES[c]) for n, c in zip(names, codes, strict=True)])
        self.size = self.dtype.itemsize
        msg_id = int(cls.id)
        self._id = (msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16)
        self._crc_extra = int(cls.crc_extra)
        self._tables: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self._templates: dict[int, tuple[Any, np.ndarray]] = {}  # per payload length
        self._positions = np.arange(1, self.size + 1, dtype=np.uint8)

    def _table(self, m: int) -> tuple[int, np.ndarray, np.ndarray]:
        """``c0``, the flat table and each byte position's offset into it, for ``m`` bytes."""
        t = self._tables.get(m)
        if t is None:
            c0, table = _crc_table(m)
            t = self._tables[m] = (c0, table.ravel(),
                                   np.arange(0, 256 * m, 256, dtype=np.intp))
        return t

    def frames(self, seqs: Any, src_systems: Any, src_components: Any,
               values: dict[str, Any]) -> list[bytes]:
        """One unsigned frame per row: sequence number, source ids (one per row, or one for
        all) and the fields in ``values`` (name -> one value per row, or one for all; every
        other field 0), in row order."""
        n = len(seqs)
        payload = np.zeros(n, dtype=self.dtype)
        with np.errstate(invalid="ignore"):  # a NaN packs as struct packs it
            for name, col in values.items():
                payload[name] = col
        pb = payload.view(np.uint8).reshape(n, self.size)
        # the trimmed payload length per row: its last non-zero byte (at least one byte)
        lengths = np.maximum((pb != 0).view(np.uint8) * self._positions, 1).max(axis=1)
        lo, hi = int(lengths.min()), int(lengths.max())
        if lo == hi:  # the usual case: one length for all
            return self._frames(np.arange(n), lo, seqs, src_systems, src_components, pb, n)
        out: list[bytes] = [b""] * n
        for length in range(lo, hi + 1):
            rows = np.flatnonzero(lengths == length)
            if len(rows):
                got = self._frames(rows, length, np.asarray(seqs)[rows],
                                   _rows(src_systems, rows), _rows(src_components, rows),
                                   pb[rows], len(rows))
                for k, r in enumerate(rows.tolist()):
                    out[r] = got[k]
        return out

    def _frames(self, rows: np.ndarray, length: int, seqs: Any, src_systems: Any,
                src_components: Any, pb: np.ndarray, m: int) -> list[bytes]:
        """The frames of ``m`` payloads (rows of ``pb``) that all trim to ``length``."""
        step = _HEADER_LEN + length + 2
        f = self._template(length, src_systems, src_components, m).copy()
        f[:, 4] = seqs
        f[:, _HEADER_LEN:_HEADER_LEN + length] = pb[:, :length]
        data = f[:, 1:_HEADER_LEN + length + 1]
        c0, table, offsets = self._table(data.shape[1])
        crc = np.bitwise_xor.reduce(table[data + offsets], axis=1) ^ np.uint16(c0)
        f[:, _HEADER_LEN + length] = crc & 0xFF
        f[:, _HEADER_LEN + length + 1] = crc >> 8
        # each row as one bytes object (a void scalar's tolist is its bytes, all of them)
        frames: list[bytes] = f.view(f"V{step}").ravel().tolist()
        return frames

    def _template(self, length: int, src_systems: Any, src_components: Any,
                  m: int) -> np.ndarray:
        """The (m, frame length) frames with what does not change from tick to tick
        filled in (magic, length, flags, source ids, message id, the CRC extra where the
        CRC's first byte goes); made again when any of it changes."""
        key = (m, _key(src_systems), _key(src_components))
        got = self._templates.get(length)
        if got is not None and got[0] == key:
            return got[1]
        f = np.zeros((m, _HEADER_LEN + length + 2), dtype=np.uint8)
        f[:, 0] = _MAGIC_V2
        f[:, 1] = length
        f[:, 5] = src_systems
        f[:, 6] = src_components
        f[:, 7:10] = self._id
        f[:, _HEADER_LEN + length] = self._crc_extra  # the CRC's last byte, then the CRC
        self._templates[length] = (key, f)
        return f


def _key(col: Any) -> Any:
    """A per-row column (or one value for all) as a comparable key."""
    if type(col) is list or type(col) is tuple:
        return tuple(col)
    a = np.asarray(col)
    return (a.dtype.str, a.shape, a.tobytes())


def _rows(col: Any, rows: np.ndarray) -> Any:
    """``col[rows]`` for a per-row column, ``col`` itself for one value for all."""
    return np.asarray(col)[rows] if np.ndim(col) else col


#: the ground station's per-tick commands
MANUAL_CONTROL_BATCH = BatchPacker(mavlink2.MAVLink_manual_control_message)
SET_POSITION_TARGET_LOCAL_NED_BATCH = BatchPacker(
    mavlink2.MAVLink_set_position_target_local_ned_message)

__all__ = ["MANUAL_CONTROL_BATCH", "SET_POSITION_TARGET_LOCAL_NED_BATCH", "BatchPacker"]
