"""The paper's Section IV scenario, end to end in-process (issue: the simulation study)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.plots import FIGURES
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


SUMMARY_KEYS = {
    "pose_generation": {"method", "V_initial", "V_final", "V_normalised_final", "iterations",
                        "V_monotone", "min_separation_m", "poses"},
    "engagement": {"latched", "latch_time_s", "max_hull_intrusion_m", "min_vessel_distance_m"},
    "manipulation": {"allocator", "settle_time_s", "final_error", "overshoot_m",
                     "max_thrust_ratio", "saturated_fraction"},
}


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess,
                                                                  Path]:
    out = tmp_path_factory.mktemp("simulate")
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "simulate", "--config", str(PAPER_CONFIG), "--out",
         str(out)], capture_output=True, text=True, cwd=ROOT, timeout=240)
    return proc, out


def test_simulate_paper_scenario_succeeds(paper_run) -> None:
    proc, out = paper_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    for section, keys in SUMMARY_KEYS.items():
        assert keys <= set(s[section]), (section, keys - set(s[section]))
    assert s["success"] is True
    pg, eng, man = s["pose_generation"], s["engagement"], s["manipulation"]
    assert pg["V_monotone"] is True
    assert pg["V_final"] > pg["V_initial"]
    assert pg["min_separation_m"] >= 0.5 - 1e-9
    assert len(pg["poses"]) == 4
    assert eng["latched"] == [True] * 4
    assert all(t is not None and t > 0 for t in eng["latch_time_s"])
    assert eng["max_hull_intrusion_m"] == 0.0
    assert eng["min_vessel_distance_m"] >= 0.3  # no vessel-vessel contact
    err = man["final_error"]
    assert (err[0] ** 2 + err[1] ** 2) ** 0.5 <= 0.1 and abs(err[2]) <= 0.05
    assert man["max_thrust_ratio"] <= 1.0
    assert man["settle_time_s"] is not None
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    assert (out / "mission.mcap").stat().st_size > 0


def test_simulate_shows_progress(paper_run) -> None:
    proc, _ = paper_run
    assert "engage" in proc.stderr and "manipulate" in proc.stderr
    assert "SUCCESS" in proc.stderr


def test_simulate_is_deterministic(tmp_path: Path, paper_run) -> None:
    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = load_config(PAPER_CONFIG)
    a = run_mission(Mission(cfg), InProcessTransport(cfg))
    _, out = paper_run
    b = json.loads((out / "summary.json").read_text())
    assert a["manipulation"]["final_error"] == pytest.approx(b["manipulation"]["final_error"],
                                                             abs=1e-12)
    assert a["engagement"]["latch_time_s"] == b["engagement"]["latch_time_s"]


@pytest.mark.parametrize("allocator", ["pinv", "paper", "optimal"])
def test_every_allocator_completes_the_mission(allocator: str) -> None:
    from dataclasses import replace

    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = load_config(PAPER_CONFIG)
    cfg = replace(cfg, manipulation=replace(cfg.manipulation, allocator=allocator))
    s = run_mission(Mission(cfg), InProcessTransport(cfg))
    assert s["success"], s
    assert s["manipulation"]["max_thrust_ratio"] <= 1.0


@pytest.mark.parametrize(("method", "measure"), [("global", "volume"),
                                                 ("paper", "task_compatibility")])
def test_attachment_options_complete_the_mission(method: str, measure: str) -> None:
    from dataclasses import replace

    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = load_config(PAPER_CONFIG)
    cfg = replace(cfg, attachment=replace(cfg.attachment, method=method, measure=measure,
                                          task_direction_body=(-1.0, -2.0, 0.0)))
    s = run_mission(Mission(cfg), InProcessTransport(cfg))
    assert s["success"], s
    pg = s["pose_generation"]
    assert pg["method"] == method and pg["V_monotone"]
    # V_initial is always the V of the NOTES P7 phantoms, whatever the method
    assert pg["V_initial"] == pytest.approx(3.0047e-12, rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_ideal.toml", "ardupilot_boats.example.toml"])
def test_the_other_shipped_configs_complete_their_missions(name: str) -> None:
    """The paper's ideal vessels and the example fleet of ArduPilot boats (realistic model,
    servo grippers) each dock every vessel and complete the mission in process."""
    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.transport_inproc import InProcessTransport

    cfg = load_config(ROOT / "configs" / name)
    s = run_mission(Mission(cfg), InProcessTransport(cfg))
    assert s["success"], s["failure"]
    assert all(s["engagement"]["latched"]) and s["engagement"]["max_hull_intrusion_m"] == 0.0
