"""The realistic boat model against ArduPilot Rover 4.5.5 SITL recordings.

Every recorded command sequence (``tests/data/sitl_traces/``: GUIDED speed and heading
steps, three ways of stopping, MANUAL throttle and steering steps) is replayed in-process
through :class:`~vehicle_sim.autopilot.RoverAutopilot` + :class:`~vehicle_sim.world.World`
with the SITL-motorboat replica, sampled at the recorded 20 Hz times, and the README's key
figures of the simulation are compared with the recorded ones (``key_figures.json``).

Tolerances (issue 8): steady speed 5 %, t63 25 %, overshoot 10 percentage points, heading
turn t63 25 %; the (0, 0) setpoint turns toward north; HOLD coasts (distance 25 %); the
setpoint timeout stops the boat (distance and time 25 %). What the model does not match
is listed in docs/simulator.md ("How close the boats are to ArduPilot") and not asserted.
"""

from __future__ import annotations

import json
import math

import pytest

from asv_interface.config import load_config
from vehicle_sim.scenario import vessel_specs
from vehicle_sim.sitl_replay import (
    DATA_DIR,
    EXPERIMENTS,
    key_figures,
    load_trace,
    replay,
    sitl_motorboat_spec,
)

pytestmark = pytest.mark.integration


RECORDED = json.loads((DATA_DIR / "key_figures.json").read_text())


@pytest.fixture(scope="module")
def figures() -> dict[str, tuple[list[dict], list[dict]]]:
    """exp -> (figures of the recording by our code, figures of the simulation)."""
    out = {}
    for exp in EXPERIMENTS:
        rec = load_trace(exp)
        sim = replay(rec, dt_s=0.02)  # the world steps at the autopilot's 50 Hz loop
        out[exp] = (key_figures(rec, exp), key_figures(sim, exp))
    return out


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def test_the_config_replica_is_the_replay_replica() -> None:
    cfg_spec = vessel_specs(load_config("configs/sitl_motorboat.toml"))[0]
    ref = sitl_motorboat_spec()
    assert cfg_spec.model == ref.model == "ardupilot"
    h, r = cfg_spec.hull(), ref.hull()
    assert h.mass_kg == r.mass_kg and h.drag_n_per_mps2 == pytest.approx(r.drag_n_per_mps2)
    assert h.forward_thrust_n == r.forward_thrust_n == 50.0
    assert h.turn_radius_full_m == r.turn_radius_full_m
    assert cfg_spec.cruise_throttle == ref.cruise_throttle == 30.0


def test_our_figures_use_the_recordings_definitions(figures) -> None:
    """Our key-figure code applied to the recording gives key_figures.json."""
    for ours, ref in zip(figures["exp1"][0], RECORDED["exp1"], strict=True):
        assert ours["steady"] == pytest.approx(ref["steady_speed"], abs=0.01)
        assert ours["overshoot_pct"] == pytest.approx(ref["overshoot_pct"], abs=1.0)
        assert ours["t63_s"] == pytest.approx(ref["t63_s"], abs=0.06)
        assert ours["zero_heading_change_deg"] == pytest.approx(
            ref["zero_heading_change_deg"], abs=1.0)
    for ours, ref in zip(figures["exp2"][0], RECORDED["exp2"], strict=True):
        assert ours["t63_s"] == pytest.approx(ref["t63_s"], abs=0.06)
    for ours, ref in zip(figures["exp3"][0], RECORDED["exp3"], strict=True):
        assert ours["dist_m"] == pytest.approx(ref["dist_m"], abs=0.05)
    for ours, ref in zip(figures["exp4"][0], RECORDED["exp4"], strict=True):
        assert ours["steady"] == pytest.approx(ref["steady_speed"], abs=0.02)
        assert ours["t63_s"] == pytest.approx(ref["t63_s"], abs=0.06)
    for ours, ref in zip(figures["exp5"][0], RECORDED["exp5"][1:], strict=True):
        assert ours["t63_s"] == pytest.approx(ref["t63_s"], abs=0.06)


def test_guided_speed_steps(figures) -> None:
    for sim, ref in zip(figures["exp1"][1], RECORDED["exp1"], strict=True):
        v = ref["v_cmd"]
        assert _rel(sim["steady"], ref["steady_speed"]) < 0.05, v
        assert _rel(sim["t63_s"], ref["t63_s"]) < 0.25, v
        assert abs(sim["overshoot_pct"] - ref["overshoot_pct"]) < 10.0, v


def test_zero_velocity_setpoint_turns_toward_north(figures) -> None:
    """(0, 0) = heading atan2(0, 0) = north: from ~088 deg the boat turns left while it
    brakes, goes astern and creeps (exp 1 zero phases, exp 3a)."""
    for sim, ref in zip(figures["exp1"][1], RECORDED["exp1"], strict=True):
        assert sim["zero_heading_change_deg"] < -45.0, ref["v_cmd"]
        assert ref["zero_heading_change_deg"] < -45.0
        if ref["v_cmd"] >= 1.5:  # fast enough to overshoot into reverse
            assert sim["zero_peak_reverse_mps"] == pytest.approx(
                ref["zero_peak_reverse_mps"], abs=0.1)
    a_sim, a_ref = figures["exp3"][1][0], RECORDED["exp3"][0]
    assert a_sim["heading_change_deg"] == pytest.approx(a_ref["heading_change_deg"], abs=10.0)
    assert _rel(a_sim["t_below_0p1_s"], a_ref["t_below_0p1_s"]) < 0.25


def test_hold_coasts(figures) -> None:
    sim, ref = figures["exp3"][1][1], RECORDED["exp3"][1]
    assert _rel(sim["dist_m"], ref["dist_m"]) < 0.25
    assert abs(sim["heading_change_deg"]) < 2.0  # rudder centred
    assert sim["peak_reverse_mps"] > 0.0  # never astern: no braking
    assert sim["speed_at_20s"] > 0.1  # still creeping after 20 s


def test_setpoint_timeout_stops_and_loiters(figures) -> None:
    sim, ref = figures["exp3"][1][2], RECORDED["exp3"][2]
    assert _rel(sim["dist_m"], ref["dist_m"]) < 0.25
    assert _rel(sim["max_dist_m"], ref["max_dist_m"]) < 0.25
    assert _rel(sim["t_below_0p1_s"], ref["t_below_0p1_s"]) < 0.25
    assert sim["peak_reverse_mps"] == pytest.approx(ref["peak_reverse_mps"], abs=0.1)


def test_guided_heading_steps(figures) -> None:
    for sim, ref in zip(figures["exp2"][1], RECORDED["exp2"], strict=True):
        assert _rel(abs(sim["turn_deg"]), abs(ref["turn"])) < 0.05, ref["step_deg"]
        assert _rel(sim["t63_s"], ref["t63_s"]) < 0.25, ref["step_deg"]
        assert abs(sim["peak_yaw_rate_dps"]) == pytest.approx(abs(ref["peak_yaw_rate_dps"]),
                                                              rel=0.1)
        assert abs(sim["overshoot_deg"] - ref["overshoot_deg"]) < 2.0, ref["step_deg"]


def test_manual_throttle_steps(figures) -> None:
    for sim, ref in zip(figures["exp4"][1], RECORDED["exp4"], strict=True):
        z = ref["z"]
        assert sim["steady_servo3"] == pytest.approx(ref["steady_servo3"], abs=1.0), z
        assert _rel(sim["steady"], ref["steady_speed"]) < 0.05, z
        assert _rel(sim["t63_s"], ref["t63_s"]) < 0.25, z
        assert abs(sim["overshoot_pct"] - ref["overshoot_pct"]) < 10.0, z
        assert _rel(sim["coast_dist_m"], ref["coast_dist_m"]) < 0.25, z


def test_manual_steering_steps(figures) -> None:
    for sim, ref in zip(figures["exp5"][1], RECORDED["exp5"][1:], strict=True):
        assert sim["steady_servo1"] == pytest.approx(ref["steady_servo1"], abs=1.0)
        assert _rel(sim["steady_yaw_rate_dps"], ref["steady_yaw_rate_dps"]) < 0.05
        assert _rel(sim["t63_s"], ref["t63_s"]) < 0.25
        assert math.copysign(1, sim["steady_yaw_rate_dps"]) == math.copysign(
            1, ref["steady_yaw_rate_dps"])
