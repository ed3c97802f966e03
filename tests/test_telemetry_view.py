"""TelemetryCache.vessel_view (what observe() reads every tick) gives exactly the fields of
TelemetrySnapshot it stands for, whatever arrived and whenever it is read; and the
fleet-wide conversion (prime_global_views) agrees with the per-vessel one."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.frames import GeodeticOrigin
from gcs.telemetry import TelemetryCache
from gcs.telemetry_fleet import prime_global_views

ORIGIN = GeodeticOrigin(38.9786, -76.4800, 0.0)
_MAV = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)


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
    return _MAV.statustext_encode(4, b"note %d" % (a % 10))


def _same(x: object, y: object) -> bool:
    if x is None or y is None:
        return x is None and y is None
    return bool(np.array_equal(np.asarray(x), np.asarray(y)))


@settings(max_examples=200, deadline=None)
@given(events=st.lists(st.tuples(st.integers(0, 5), st.integers(-20000, 20000),
                                 st.integers(-20000, 20000), st.floats(-3.0, 3.0),
                                 st.floats(0.0, 3.0)), max_size=25),
       read_after=st.floats(0.0, 5.0), prime=st.booleans())
def test_view_is_the_snapshots_fields(events: list, read_after: float, prime: bool) -> None:
    cache = TelemetryCache(ORIGIN)
    other = TelemetryCache(ORIGIN)  # prime_global_views batches two or more
    t = 100.0
    for kind, a, b, f, dt in events:
        t += dt
        msg = _message(kind, a, b, f)
        cache.update(msg, t)
        other.update(msg, t)
    now = t + read_after
    if prime:
        prime_global_views([cache, other])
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
                    min_size=2, max_size=12))
def test_primed_velocity_is_the_per_vessel_one_bit_for_bit(vel: list) -> None:
    """prime_global_views converts every fix's velocity (within the 50 m/s check) in one
    pass: the same floats as the cache's own conversion, and each reader gets its own
    copy."""
    primed = [TelemetryCache(ORIGIN) for _ in vel]
    alone = [TelemetryCache(ORIGIN) for _ in vel]
    for k, (vx, vy) in enumerate(vel):
        for c in (primed[k], alone[k]):
            c.update(_MAV.global_position_int_encode(1000, 389786000 + k, -764800000, 0, 0,
                                                     vx, vy, 0, 9000), 10.0)
    prime_global_views(primed)
    for p, a in zip(primed, alone, strict=True):
        got, ref = p.vessel_view(10.0).velocity_world_mps, a.vessel_view(10.0).velocity_world_mps
        assert got is not None and ref is not None
        assert got.tobytes() == ref.tobytes() and got.dtype == ref.dtype == np.float64
        got[:] = 1e9  # a reader's copy: the cache's own arrays are untouched
        again = p.vessel_view(10.0).velocity_world_mps
        assert again is not None and again.tobytes() == ref.tobytes()
        assert p.snapshot(10.0).velocity_world_mps.tobytes() == ref.tobytes()
