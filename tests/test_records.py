"""Round trip of fleet states, commands and tick records through plain (JSON) dicts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs.records import (
    RecordError,
    command_from_dict,
    command_to_dict,
    decode_tick,
    fleet_from_dict,
    fleet_to_dict,
    tick_record,
    vessel_from_dict,
)
from gcs.vessel import (
    ArmCommand,
    FleetState,
    GripperCommand,
    ModeCommand,
    ObjectState,
    ThrustCommand,
    VelocityCommand,
    VesselState,
)


def _fleet(rng: np.random.Generator, *, with_object: bool = True) -> FleetState:
    t = float(rng.uniform(0, 100))
    vessels = (
        VesselState(
            index=0,
            name="asv0",
            time_s=t,
            pose_world=rng.normal(size=3),
            velocity_world_mps=rng.normal(size=2),
            mode="GUIDED",
            armed=True,
            latched=True,
            status_text="PreArm: ok",
        ),
        VesselState(index=1, name="asv1", time_s=t - 0.3, pose_world=None, link_healthy=False),
    )
    obj = (
        ObjectState(
            time_s=t,
            pose_world=rng.normal(size=3),
            velocity_world=rng.normal(size=3),
            source="fused",
        )
        if with_object
        else None
    )
    return FleetState(time_s=t, vessels=vessels, object=obj)


def _commands(rng: np.random.Generator) -> list:
    return [
        (0, VelocityCommand(rng.normal(size=2))),
        (1, ThrustCommand(-12.5)),
        (0, GripperCommand(grab=True)),
        (1, ModeCommand("HOLD")),
        (1, ArmCommand(arm=False)),
    ]


def _assert_vessel_equal(a: VesselState, b: VesselState) -> None:
    for name in ("index", "name", "time_s", "mode", "armed", "latched", "link_healthy"):
        assert getattr(a, name) == getattr(b, name)
    assert a.ready_to_arm == b.ready_to_arm and a.status_text == b.status_text
    if a.pose_world is None:
        assert b.pose_world is None
    else:
        assert b.pose_world.dtype == np.float64
        assert np.array_equal(a.pose_world, b.pose_world)  # bit-exact, not approx
    assert np.array_equal(a.velocity_world_mps, b.velocity_world_mps)


@pytest.mark.parametrize("with_object", [True, False])
def test_tick_round_trip_is_exact(with_object: bool) -> None:
    rng = np.random.default_rng(7)
    state = _fleet(rng, with_object=with_object)
    commands = _commands(rng)
    extra = {"errors": [0.1, None], "note": "x", "k": 3}
    d = tick_record(state, commands, "approach", extra)

    # Plain JSON: survives a trip through text unchanged.
    d_json = json.loads(json.dumps(d))
    assert d_json == d

    state2, commands2, phase2, extra2 = decode_tick(d_json)
    assert phase2 == "approach" and extra2 == extra
    assert state2.time_s == state.time_s
    for a, b in zip(state.vessels, state2.vessels, strict=True):
        _assert_vessel_equal(a, b)
    if with_object:
        assert state2.object is not None and state2.object.source == "fused"
        assert np.array_equal(state2.object.pose_world, state.object.pose_world)
        assert np.array_equal(state2.object.velocity_world, state.object.velocity_world)
    else:
        assert state2.object is None
    assert [i for i, _ in commands2] == [i for i, _ in commands]
    assert [type(c) for _, c in commands2] == [type(c) for _, c in commands]
    assert np.array_equal(commands2[0][1].velocity_world_mps, commands[0][1].velocity_world_mps)
    assert commands2[1][1].thrust_n == -12.5 and commands2[3][1].mode == "HOLD"
    # ...and re-encoding gives the very same dict.
    assert tick_record(state2, commands2, phase2, extra2) == d


def test_numpy_values_become_plain_python() -> None:
    d = tick_record(
        FleetState(np.float64(1.0), (), None),
        [(np.int64(2), ThrustCommand(np.float32(3.0)))],
        "p",
        {"arr": np.arange(3), "scalar": np.float64(0.25)},
    )
    text = json.dumps(d)  # would raise on numpy types
    assert json.loads(text)["extra"] == {"arr": [0, 1, 2], "scalar": 0.25}
    assert d["commands"] == [{"vessel": 2, "type": "thrust", "thrust_n": 3.0}]


def test_fleet_and_vessel_helpers() -> None:
    rng = np.random.default_rng(1)
    state = _fleet(rng)
    back = fleet_from_dict(fleet_to_dict(state))
    assert len(back.vessels) == 2 and back.vessels[1].pose_world is None
    # A field missing from an (older) record falls back to its default.
    v = vessel_from_dict({"index": 3, "name": "b", "time_s": 0.0, "pose_world": [1, 2, 3]})
    assert v.mode == "UNKNOWN" and v.pose_world.dtype == np.float64
    assert np.array_equal(v.velocity_world_mps, np.zeros(2))


def test_bad_records_raise_record_error() -> None:
    with pytest.raises(RecordError):
        command_from_dict({"vessel": 0, "type": "teleport"})
    with pytest.raises(RecordError):
        command_to_dict(0, object())  # type: ignore[arg-type]
    with pytest.raises(RecordError):
        decode_tick({"v": 1, "phase": "x"})
    with pytest.raises(RecordError):
        decode_tick({"v": 99, "phase": "x", "state": {}})
    with pytest.raises(RecordError):
        vessel_from_dict({"index": 0})
