"""TelemetryCache.vessel_view (what observe() reads every tick) gives exactly the fields of
TelemetrySnapshot it stands for, whatever arrived and whenever it is read; and each fix is
converted once, as it arrives (the receive side), to the floats every reader gets."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.frames import GeodeticOrigin
from gcs.telemetry import TelemetryCache

ORIGIN = GeodeticOrigin(38.9786, -76.4800, 0.0)
_MAV = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
_OTHER = mavlink2.MAVLink(None, srcSystem=3, srcComponent=2)  # another component


def _message(kind: int, a: int, b: int, f: float) -> object:
    if kind == 0:
        return _MAV.global_position_int_encode(1000, 389786000 + a, -764800000 + b, 500, 0,
                                               a % 300, -(b % 300), 0,
                                               65535 if a % 5 == 0 else (a * 7) % 36000)
    if kind == 1:
        return _MAV.attitude_encode(1000, 0.0, 0.0, f, 0.0, 0.0, f / 10.0)
    if kind == 2:
        return _MAV.local_position_ned_encode(1000, a / 100.0, b / 100.0, 0.0, f, -f, 0.0)
    if kind == 3:
        return _MAV.gps_global_origin_encode(389786000 + b, -764800000 + a, 0)
    if kind == 4:
        return _MAV.heartbeat_encode(10, 3, 129 if a % 2 else 1, a % 16, 4)
    if kind == 6:  # the gripper's servo
        return _MAV.servo_output_raw_encode(1000, 0, *([1500] * 8 + [1100 + (a % 9) * 100] * 8))
    if kind == 7:  # a heartbeat the cache must not take: another component's, a GCS's
        if a % 2:
            return _OTHER.heartbeat_encode(10, 3, 129, 4, 4)
        return _MAV.heartbeat_encode(6, 8, 0, 0, 4)
    return _MAV.statustext_encode(4, b"note %d" % (a % 10))


def _same(x: object, y: object) -> bool:
    """Both None, or the same dtype, shape and bytes (0.0 and -0.0 differ)."""
    if x is None or y is None:
        return x is None and y is None
    a, b = np.asarray(x), np.asarray(y)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@settings(max_examples=200, deadline=None)
@given(events=st.lists(st.tuples(st.integers(0, 5), st.integers(-20000, 20000),
                                 st.integers(-20000, 20000), st.floats(-3.0, 3.0),
                                 st.floats(0.0, 3.0)), max_size=25),
       read_after=st.floats(0.0, 5.0))
def test_view_is_the_snapshots_fields(events: list, read_after: float) -> None:
    cache = TelemetryCache(ORIGIN)
    t = 100.0
    for kind, a, b, f, dt in events:
        t += dt
        cache.update(_message(kind, a, b, f), t)
    now = t + read_after
    view = cache.vessel_view(now)
    snap = cache.snapshot(now)
    assert _same(view.pose_world, snap.pose_world)
    assert _same(view.velocity_world_mps, snap.velocity_world_mps)
    assert (view.mode, view.armed, view.servo_outputs_us, view.last_status_text) == (
        snap.mode, snap.armed, snap.servo_outputs_us, snap.last_status_text)
    fresh = TelemetryCache(ORIGIN)  # the same messages, converted one vessel at a time
    t = 100.0
    for kind, a, b, f, dt in events:
        t += dt
        fresh.update(_message(kind, a, b, f), t)
    ref = fresh.snapshot(now)
    if ref.pose_world is None:
        assert snap.pose_world is None
    else:
        assert np.allclose(snap.pose_world, ref.pose_world, rtol=0.0, atol=1e-9)
        assert ref.position_source == snap.position_source


@settings(max_examples=100, deadline=None)
@given(vel=st.lists(st.tuples(st.integers(-3500, 3500), st.integers(-3500, 3500)),
                    min_size=1, max_size=12))
def test_a_fix_is_converted_as_it_arrives(vel: list) -> None:
    """update() converts each accepted GLOBAL_POSITION_INT at once (the receive side), so
    a reader finds it done: the memo is that message's, its velocity the NED -> ENU swap of
    [vx, vy] / 100 bit for bit, its xy the one-point conversion to 1e-9 m; each reader gets
    its own copy."""
    for k, (vx, vy) in enumerate(vel):
        c = TelemetryCache(ORIGIN)
        msg = _MAV.global_position_int_encode(1000, 389786000 + 97 * k, -764800000 - 13 * k,
                                              0, 0, vx, vy, 0, 9000)
        c.update(msg, 10.0)
        memo = c._gpi_memo
        assert memo is not None and memo[0] is msg and memo[1] is ORIGIN
        ref = np.array([vy, vx]) / 100.0
        got = c.vessel_view(10.0).velocity_world_mps
        assert got is not None and got.tobytes() == ref.tobytes() and got.dtype == np.float64
        xy = ORIGIN.enu_from_geodetic(msg.lat * 1e-7, msg.lon * 1e-7, 0.0)[:2]
        pose = c.vessel_view(10.0).pose_world
        assert pose is not None and np.allclose(pose[:2], xy, rtol=0.0, atol=1e-9)
        got[:] = 1e9  # a reader's copy: the cache's own arrays are untouched
        again = c.vessel_view(10.0).velocity_world_mps
        assert again is not None and again.tobytes() == ref.tobytes()
        assert c.snapshot(10.0).velocity_world_mps.tobytes() == ref.tobytes()


@settings(max_examples=300, deadline=None)
@given(events=st.lists(st.tuples(st.integers(0, 7), st.integers(-20000, 20000),
                                 st.integers(-20000, 20000), st.floats(-3.0, 3.0),
                                 st.floats(-0.5, 3.0)), max_size=25),
       reads=st.lists(st.floats(-1.0, 5.0), min_size=1, max_size=6),
       clear=st.sampled_from(["", "origin", "servo"]))
def test_the_kept_view_is_read_anew_when_it_would_change(events: list, reads: list,
                                                        clear: str) -> None:
    """The cache keeps the view it made on receipt (gcs.telemetry_fleet.cache_view); read at
    any later or earlier time, before or after a stale fix gives way to LOCAL_POSITION_NED
    (fallback_after_s), and after the origin or the servo outputs are forgotten, it is what
    the snapshot says then, bit for bit; with servo outputs, heartbeats the cache ignores,
    and receive times that go back now and then among the messages."""
    cache = TelemetryCache(ORIGIN)
    t = 100.0
    for kind, a, b, f, dt in events:
        t += dt
        cache.update(_message(kind, a, b, f), t)
    if clear == "origin":
        cache.clear_origin()
    elif clear == "servo":
        cache.clear_servo_outputs()
    for after in reads:
        now = t + after
        view, snap = cache.vessel_view(now), cache.snapshot(now)
        assert _same(view.pose_world, snap.pose_world)
        assert _same(view.velocity_world_mps, snap.velocity_world_mps)
        assert (view.mode, view.armed, view.servo_outputs_us, view.last_status_text) == (
            snap.mode, snap.armed, snap.servo_outputs_us, snap.last_status_text)


def test_a_stale_fix_gives_way_to_the_local_position_in_the_kept_view() -> None:
    """The kept view follows the fallback both ways: a fix with a newer LOCAL_POSITION_NED
    behind it is the position until it is fallback_after_s old, the local one after that,
    the fix again when a new one comes; and a reader asking about an earlier moment gets
    that moment's answer."""
    cache = TelemetryCache(ORIGIN)
    cache.update(_message(3, 5, 5, 0.0), 100.0)  # GPS_GLOBAL_ORIGIN: the EKF frame
    cache.update(_message(1, 5, 5, 0.5), 100.0)  # ATTITUDE
    cache.update(_message(0, 5, 5, 0.5), 100.1)  # GLOBAL_POSITION_INT
    cache.update(_message(2, 500, 500, 0.5), 100.5)  # LOCAL_POSITION_NED, 5 m away
    sources = []
    for now in (100.6, 102.0, 100.6, 101.1, 101.2):
        view, snap = cache.vessel_view(now), cache.snapshot(now)
        assert _same(view.pose_world, snap.pose_world)
        sources.append(snap.position_source)
    assert sources == ["global", "local", "global", "global", "local"]
    cache.update(_message(0, 7, 5, 0.5), 102.5)  # a new fix
    view, snap = cache.vessel_view(102.6), cache.snapshot(102.6)
    assert snap.position_source == "global" and _same(view.pose_world, snap.pose_world)
