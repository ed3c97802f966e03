"""The parts the mission was split into: the phase enum keeps the text contract (phases
compared to strings, recorded and published as text), the dispatch table covers every
unfinished phase, and the typed summary gives the summary contract's keys in order."""

from __future__ import annotations

import json

import numpy as np

from asv_interface.config import load_config
from gcs.mission import Mission
from gcs.mission_phase import ALLOWED_TRANSITIONS, FINISHED, PHASES, Phase
from gcs.mission_summary import MissionSummary
from gcs.resume import ResumedMission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG


def test_a_phase_is_its_text() -> None:
    assert Phase.DONE == "done" and hash(Phase.DONE) == hash("done")
    assert Phase("braking") is Phase.BRAKING
    assert json.dumps({"phase": Phase.HOLD}) == '{"phase": "hold"}'
    assert f"{Phase.ENGAGE:<8}|" == "engage  |" and str(Phase.ENGAGE) == "engage"
    assert {Phase.PLAN: 1}["plan"] == 1  # hashes as its text
    assert PHASES == ("connect", "prepare", "plan", "engage", "manipulate", "hold",
                      "braking", "done", "failed", "aborted")


def test_transitions_end_in_finished_phases() -> None:
    assert set(ALLOWED_TRANSITIONS) == set(Phase)
    for p in FINISHED:
        assert ALLOWED_TRANSITIONS[p] == frozenset()
    for p in set(Phase) - FINISHED:
        assert {Phase.FAILED, Phase.ABORTED} <= ALLOWED_TRANSITIONS[p]


def test_every_unfinished_phase_has_a_handler() -> None:
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    handlers = m._phase_handlers()
    assert set(handlers) == set(Phase) - FINISHED - {Phase.RESUME}
    assert handlers[Phase.HOLD] == handlers[Phase.MANIPULATE]
    assert ResumedMission._phase_handlers is not Mission._phase_handlers  # adds RESUME


def test_typed_summary_is_the_summary_contract() -> None:
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    typed = m.typed_summary()
    assert isinstance(typed, MissionSummary)
    d = m.summary()
    assert d == typed.to_dict()
    assert list(d) == ["pose_generation", "engagement", "manipulation", "success", "phase",
                       "failure"]
    assert list(d["engagement"]) == ["method", "latched", "latch_time_s",
                                     "max_hull_intrusion_m", "min_vessel_distance_m",
                                     "vessel_contacts"]
    assert list(d["manipulation"]) == ["allocator", "settle_time_s", "final_error",
                                       "overshoot_m", "max_thrust_ratio",
                                       "saturated_fraction", "final_speed_mps", "dropped",
                                       "safe_stop"]
    assert d["pose_generation"] == {"method": cfg.attachment.method}  # nothing planned yet
    assert d["success"] is False and d["phase"] == "connect"
    assert d["failure"].startswith("mission ended in phase connect")
    assert np.isinf(m.min_vessel_distance_m) and d["engagement"]["min_vessel_distance_m"] is None


def test_planned_pose_generation_keys_in_order() -> None:
    cfg = load_config(PAPER_CONFIG)
    m = Mission(cfg)
    t = InProcessTransport(cfg)
    while m.phase != Phase.ENGAGE and not m.finished:
        t.apply(m.step(t.observe()))
        t.advance(cfg.mission.control_period_s)
    pg = m.summary()["pose_generation"]
    assert list(pg) == ["method", "measure", "V_initial", "V_final", "V_normalised_final",
                        "iterations", "V_monotone", "min_separation_m", "poses"]
    assert pg["V_monotone"] is True and len(pg["poses"]) == len(cfg.vessels)


def test_the_fleet_wide_setpoint_test_is_guidance_commands_last_case() -> None:
    """``_engage_commands`` sends a vessel's velocity as it is where ``_plain_setpoints``
    says so, and asks ``guidance_command`` for the rest: the same command either way."""
    from gcs.mission_control import guidance_command
    from gcs.mission_docking import _plain_setpoints
    from gcs.vessel import VelocityCommand, VesselState

    rng = np.random.default_rng(12)
    vals = np.array([0.0, -0.0, 1e-3, 9.99e-4, -1e-3, 7.07e-4, 0.5, -2.0, np.nan, np.inf,
                     -np.inf, 1e-300])
    vel = np.vstack([rng.choice(vals, (400, 2)), rng.normal(0.0, 1e-3, (200, 2))])
    astern = rng.choice([0.0, -0.0, 0.4, np.nan, -1.0], len(vel)).tolist()
    plain = _plain_setpoints(vel, astern)
    v = VesselState(index=0, name="a", time_s=0.0, pose_world=np.array([1.0, 2.0, 0.3]),
                    velocity_world_mps=np.zeros(2), mode="GUIDED", armed=True,
                    latched=False, link_healthy=True)
    for i in range(len(vel)):
        want = guidance_command(v, vel[i], astern[i])
        assert bool(plain[i]) == isinstance(want, VelocityCommand), (vel[i], astern[i])
        if plain[i]:
            assert np.array(vel[i], float).tobytes() == want.velocity_world_mps.tobytes()
