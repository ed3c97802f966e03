"""Setpoints are finite and inside each vessel's limits by construction, over the whole
command path: the mission (at every phase of a real run) fed random, perturbed and absurd
telemetry and random goals, under random vessel limits, through the MAVLink transport to
the bytes that would go out (issue 10)."""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from asv_interface.config import ThrottleMap, load_config
from gcs.goals import parse_goal
from gcs.mission import Mission
from gcs.transport_inproc import InProcessTransport
from gcs.vessel import FleetState, ObjectState
from tests.conftest import PAPER_CONFIG
from tests.security_support import SendRecorder

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def snapshots() -> list[tuple[Mission, FleetState]]:
    """(mission, state) copies at every phase of one in-process run."""
    cfg = load_config(PAPER_CONFIG)
    mission, t = Mission(cfg), InProcessTransport(cfg)
    out: list[tuple[Mission, FleetState]] = []
    last_phase, tick = "", 0
    while not mission.finished and tick < 20000:
        state = t.observe()
        if mission.phase != last_phase or tick % 400 == 0:
            out.append((copy.deepcopy(mission), state))
            last_phase = mission.phase
        t.apply(mission.step(state))
        t.advance(cfg.mission.control_period_s)
        tick += 1
    assert {m.phase for m, _ in out} >= {"engage", "manipulate"}
    return out


# what the telemetry boundary lets through (gcs/telemetry.py): positions within 50 km of
# the origin, speeds below 50 m/s, headings wrapped, yaw rates below 20 rad/s
_POS = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([1e3, -1e3, 0.0]))
_VEL = st.floats(-35.0, 35.0)
_ANG = st.floats(-math.pi, math.pi)


@pytest.mark.slow
@settings(max_examples=20, deadline=None, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_whatever_the_telemetry_setpoints_stay_in_bounds(
        snapshots: list[tuple[Mission, FleetState]], discard_transport: Any, data: Any) -> None:
    k = data.draw(st.integers(0, len(snapshots) - 1), label="snapshot")
    base_mission, base_state = snapshots[k]
    mission = copy.deepcopy(base_mission)
    limits = []
    for ch in discard_transport.vessels:
        fwd = data.draw(st.floats(1.0, 3000.0), label="fwd")
        rev = data.draw(st.floats(1.0, 3000.0), label="rev")
        vmax = data.draw(st.floats(0.05, 10.0), label="vmax")
        tm = (ThrottleMap("curve", (-rev, 0.0, fwd), (-1.0, 0.0, 1.0), 30.0)
              if data.draw(st.booleans(), label="curve") else ThrottleMap())
        ch.vcfg = dataclasses.replace(ch.vcfg, forward_thrust_limit_n=fwd,
                                      reverse_thrust_limit_n=rev, max_speed_mps=vmax,
                                      throttle_map=tm)
        limits.append(vmax)
    if data.draw(st.booleans(), label="new goal"):
        goal = {"position_m": [data.draw(st.floats(-700, 700)), data.draw(st.floats(-700, 700))],
                "heading_deg": data.draw(st.floats(-360, 360))}
        mission.set_goal(parse_goal(goal), base_state.time_s)
    t = base_state.time_s
    for _step in range(data.draw(st.integers(1, 3), label="steps")):
        t += 0.05
        vessels = []
        for v in base_state.vessels:
            pose = None if v.pose_world is None else np.array(v.pose_world, dtype=float)
            if pose is not None and data.draw(st.booleans()):
                pose = pose + np.array([data.draw(_POS), data.draw(_POS), 0.0])
                pose[2] = data.draw(_ANG)
            # (a pose, once known, never goes back to None: the telemetry cache keeps the
            # last good one and drops bad ones)
            vel = np.array([data.draw(_VEL), data.draw(_VEL)]) if data.draw(
                st.booleans()) else v.velocity_world_mps
            vessels.append(dataclasses.replace(
                v, time_s=t, pose_world=pose, velocity_world_mps=vel,
                latched=data.draw(st.booleans()) if data.draw(st.integers(0, 4)) == 0
                else v.latched))
        obj = base_state.object
        if obj is not None and data.draw(st.booleans()):
            obj = ObjectState(time_s=t, pose_world=obj.pose_world + np.array(
                [data.draw(_POS), data.draw(_POS), data.draw(_ANG)]),
                velocity_world=np.array([data.draw(_VEL), data.draw(_VEL),
                                         data.draw(st.floats(-20.0, 20.0))]))
        state = FleetState(time_s=t, vessels=tuple(vessels), object=obj)
        commands = mission.step(state)  # no input may make the mission raise
        recs = []
        for ch in discard_transport.vessels:
            rec = SendRecorder()
            ch.link.send = rec.send  # type: ignore[method-assign]
            recs.append(rec)
        try:
            discard_transport.apply([(i, c) for i, c in commands
                             if type(c).__name__ in ("VelocityCommand", "ThrustCommand",
                                                     "HeadingSpeedCommand")])
        finally:
            for ch in discard_transport.vessels:
                del ch.link.send
        for i, rec in enumerate(recs):
            for m in rec.msgs:
                if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    assert math.isfinite(m.vx) and math.isfinite(m.vy)
                    assert math.hypot(m.vx, m.vy) <= limits[i] * (1 + 1e-6) + 1e-6
                elif m.get_type() == "MANUAL_CONTROL":
                    assert -1000 <= m.z <= 1000 and m.y == 0
