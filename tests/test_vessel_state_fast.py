"""gcs.vessel.make_vessel_state (the fleet transport's per-tick constructor) builds the
same VesselState as its dataclass __init__: every field, in order, as frozen."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from gcs.vessel import VesselState, make_vessel_state


def test_same_fields_in_the_same_order() -> None:
    names = [f.name for f in dataclasses.fields(VesselState)]
    assert list(inspect.signature(make_vessel_state).parameters) == names


def test_equal_and_frozen() -> None:
    pose, vel = np.array([1.0, 2.0, 0.5]), np.array([0.1, -0.2])
    values = (3, "asv3", 12.5, pose, vel, "GUIDED", True, True, False, False, "why", 0.25, 2,
              0.04, None)
    fast = make_vessel_state(*values)
    ref = VesselState(*values)
    assert type(fast) is VesselState
    assert fast == ref and repr(fast) == repr(ref)
    assert list(vars(fast).items()) == list(vars(ref).items())
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.mode = "HOLD"  # type: ignore[misc]
    moved = dataclasses.replace(fast, time_s=13.0)
    assert moved.time_s == 13.0 and moved.pose_world is pose and fast.time_s == 12.5
