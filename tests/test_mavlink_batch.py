"""asv_interface.mavlink_batch: a tick's frames packed in one pass are the bytes the
per-frame packer (and so pymavlink) gives, row by row: every sequence number, source ids,
field values incl. zero and edge values (trailing-zero trimming to different lengths in one
batch), and the CRC through its lookup table."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.mavlink_batch import (
    MANUAL_CONTROL_BATCH,
    SET_POSITION_TARGET_LOCAL_NED_BATCH,
    _crc_table,
)
from asv_interface.mavlink_fast import MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED, _crc16

u8 = st.integers(0, 255)
f32 = st.floats(width=32) | st.sampled_from([0.0, -0.0, 1e-45, -3.4e38])


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(st.tuples(u8, u8, u8, st.integers(-32768, 32767) | st.just(0),
                               u8 | st.just(0)), min_size=1, max_size=40))
def test_manual_control_batch_is_the_per_frame_packers(
        rows: list[tuple[int, int, int, int, int]]) -> None:
    seq, sysid, comp, z, target = (list(c) for c in zip(*rows, strict=True))
    got = MANUAL_CONTROL_BATCH.frames(seq, sysid, comp, {"z": np.array(z),
                                                         "target": np.array(target)})
    for k, (s, a, c, zk, t) in enumerate(rows):
        assert got[k] == MANUAL_CONTROL.frame(s, a, c, MANUAL_CONTROL.fields(target=t, z=zk))


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(st.tuples(u8, st.integers(0, 2**32 - 1), f32, f32, f32, u8, u8, u8),
                     min_size=1, max_size=40), sysid=u8, comp=u8)
def test_position_target_batch_is_the_per_frame_packers(
        rows: list[tuple[int, int, float, float, float, int, int, int]], sysid: int,
        comp: int) -> None:
    seq, t_ms, vx, vy, yaw, target, tcomp, frame = (list(c) for c in zip(*rows, strict=True))
    got = SET_POSITION_TARGET_LOCAL_NED_BATCH.frames(seq, sysid, comp, {
        "time_boot_ms": t_ms, "vx": vx, "vy": vy, "yaw": yaw, "type_mask": 3527,
        "target_system": target, "target_component": tcomp, "coordinate_frame": frame})
    for k, (s, t, a, b, y, tg, tc, fr) in enumerate(rows):
        ref = SET_POSITION_TARGET_LOCAL_NED.frame(
            s, sysid, comp, (t, 0.0, 0.0, 0.0, a, b, 0.0, 0.0, 0.0, 0.0, y, 0.0, 3527, tg, tc,
                             fr))
        assert got[k] == ref


@settings(max_examples=50, deadline=None)
@given(data=st.binary(min_size=1, max_size=70))
def test_the_crc_table_is_the_crc(data: bytes) -> None:
    c0, table = _crc_table(len(data))
    crc = c0
    for j, b in enumerate(data):
        crc ^= int(table[j, b])
    assert crc == _crc16(data)


def test_the_kept_headers_follow_the_source_ids() -> None:
    """The per-length frame template (source ids, message id, CRC extra) kept between calls
    is made again when the ids change, also when the caller's list changes in place."""
    sysid, comp = [1, 2, 3], [190, 190, 190]
    for seq, z in (([0, 1, 2], [5, -5, 7]), ([3, 4, 5], [6, -6, 8])):
        got = MANUAL_CONTROL_BATCH.frames(seq, sysid, comp, {"z": np.array(z),
                                                             "target": np.array([9, 9, 9])})
        assert got == [MANUAL_CONTROL.frame(s, a, c, MANUAL_CONTROL.fields(target=9, z=zk))
                       for s, a, c, zk in zip(seq, sysid, comp, z, strict=True)]
    sysid[1], comp[2] = 77, 1  # the same list objects, new values
    got = MANUAL_CONTROL_BATCH.frames([6, 7, 8], sysid, comp, {"z": np.array([6, -6, 8]),
                                                              "target": np.array([9, 9, 9])})
    assert got[1] == MANUAL_CONTROL.frame(7, 77, 190, MANUAL_CONTROL.fields(target=9, z=-6))
    assert got[2] == MANUAL_CONTROL.frame(8, 3, 1, MANUAL_CONTROL.fields(target=9, z=8))
