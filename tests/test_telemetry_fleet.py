"""gcs.telemetry_fleet.fleet_views (observe's one pass over every cache) gives exactly, bit
for bit, what the per-vessel reads give (each cache's vessel_view), whatever arrived and
whenever it is read."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_telemetry_view import ORIGIN, _message

from gcs.telemetry import TelemetryCache
from gcs.telemetry_fleet import fleet_views

_EVENT = st.tuples(st.integers(0, 5), st.integers(-20000, 20000), st.integers(-20000, 20000),
                   st.floats(-3.0, 3.0), st.floats(0.0, 3.0))


def _bits(x: object) -> object:
    return None if x is None else (np.asarray(x).dtype, np.asarray(x).shape,
                                   np.asarray(x).tobytes())


@settings(max_examples=150, deadline=None)
@given(fleet=st.lists(st.lists(_EVENT, max_size=12), min_size=1, max_size=6),
       read_after=st.floats(0.0, 5.0), read_before=st.booleans())
def test_fleet_views_are_the_vessel_views(fleet: list, read_after: float,
                                          read_before: bool) -> None:
    ours = [TelemetryCache(ORIGIN) for _ in fleet]
    ref = [TelemetryCache(ORIGIN) for _ in fleet]
    end = 100.0
    for k, events in enumerate(fleet):
        t = 100.0
        for kind, a, b, f, dt in events:
            t += dt
            msg = _message(kind, a + k, b, f)
            ours[k].update(msg, t)
            ref[k].update(msg, t)
        end = max(end, t)
    now = end + read_after
    if read_before:  # an earlier observe or reader has seen the caches already
        fleet_views(ours, now)
        for c in ref:
            c.vessel_view(now)
    got = fleet_views(ours, now)
    want = [c.vessel_view(now) for c in ref]
    assert [_bits(p) for p in got.poses] == [_bits(v.pose_world) for v in want]
    assert [_bits(v) for v in got.velocities] == [_bits(v.velocity_world_mps) for v in want]
    assert got.modes == [v.mode for v in want]
    assert got.armed == [v.armed for v in want]
    assert got.servo_outputs_us == [v.servo_outputs_us for v in want]
    assert got.last_status_texts == [v.last_status_text for v in want]
    # each vessel's arrays are its own: writing one changes no other, nor the caches
    for p in got.poses + got.velocities:
        if p is not None:
            p[:] = 1e9
    again = [c.vessel_view(now) for c in ours]
    assert [_bits(v.pose_world) for v in again] == [_bits(v.pose_world) for v in want]
    assert [_bits(v.velocity_world_mps) for v in again] == [
        _bits(v.velocity_world_mps) for v in want]
