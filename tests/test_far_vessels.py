"""MissionSafety.far_vessels (the engagement's every-tick check that no vessel is too far
from the object to dock): one numpy pass over the fleet, the same answer as the per-vessel
form it replaced, unknown poses skipped."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.vessel import FleetState, ObjectState, VesselState
from tests.conftest import PAPER_CONFIG

CFG = load_config(PAPER_CONFIG)
LIMIT_M = 2.0 * CFG.mission.operating_area_radius_m


def _per_vessel(state: FleetState, obj: ObjectState) -> str | None:
    """The check as it was: one hypot per vessel."""
    far = [f"{v.name} ({d:.0f} m)" for v in state.vessels if v.pose_world is not None
           and (d := float(np.hypot(*(v.pose_world[:2] - obj.pose_world[:2])))) > LIMIT_M]
    if far:
        return (f"vessel(s) too far from the object to dock (> {LIMIT_M:g} m, twice "
                f"mission.operating_area_radius_m): " + ", ".join(far))
    return None


def _state(points: list[tuple[float, float] | None]) -> FleetState:
    vessels = tuple(VesselState(i, f"asv{i + 1}", 0.0,
                                None if p is None else np.array([p[0], p[1], 0.3]))
                    for i, p in enumerate(points))
    return FleetState(0.0, vessels, ObjectState(0.0, np.array([5.0, -3.0, 0.1]), np.zeros(3)))


def test_names_only_the_far_vessels_and_skips_unknown_poses() -> None:
    safety = Mission(CFG).safety
    state = _state([(10.0, 0.0), None, (LIMIT_M + 50.0, 0.0), (0.0, -LIMIT_M - 10.0)])
    msg = safety.far_vessels(state, state.object)  # type: ignore[arg-type]
    assert msg is not None and "asv3 (" in msg and "asv4 (" in msg
    assert "asv1" not in msg and "asv2" not in msg
    assert safety.far_vessels(_state([None, None]), state.object) is None  # type: ignore[arg-type]
    assert safety.far_vessels(_state([]), state.object) is None  # type: ignore[arg-type]


coord = st.floats(-3 * LIMIT_M, 3 * LIMIT_M, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(st.none(), st.tuples(coord, coord)), max_size=12))
def test_same_answer_as_the_per_vessel_check(points: list[tuple[float, float] | None]) -> None:
    state = _state(points)
    assert state.object is not None
    assert Mission(CFG).safety.far_vessels(state, state.object) == _per_vessel(state,
                                                                               state.object)
