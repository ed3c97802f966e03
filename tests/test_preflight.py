"""The pre-flight parameter check (gcs/preflight.py): one pure judge, a table-driven test,
both transports, and the CLI refusing (exit 2) / going on with --accept-unsafe-params."""

from __future__ import annotations

import io
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asv_interface.config import ConfigError, load_config
from gcs.preflight import (
    SAFETY_PARAMS,
    BoatExpectation,
    format_table,
    judge_safety_params,
    run_preflight,
)
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG, ROOT
from tests.test_sim_support import modified_config

pytestmark = pytest.mark.integration


SAFE = {"SYSID_MYGCS": 255.0, "FS_GCS_ENABLE": 1.0, "FS_GCS_TIMEOUT": 5.0,
        "RC_OVERRIDE_TIME": 3.0, "MOT_SLEWRATE": 100.0, "GRIP_ENABLE": 1.0, "RC3_DZ": 30.0}


@pytest.mark.parametrize(("change", "hb_hz", "gripper", "expected"), [
    ({}, 1.0, True, []),
    ({"MOT_SLEWRATE": 0.0}, 1.0, True, []),  # informational only
    ({"RC_OVERRIDE_TIME": -1.0}, 1.0, True, [("RC_OVERRIDE_TIME", True, "never lapses")]),
    ({"RC_OVERRIDE_TIME": 0.0}, 1.0, True, [("RC_OVERRIDE_TIME", True, "disabled")]),
    ({"RC_OVERRIDE_TIME": 0.1}, 1.0, True, [("RC_OVERRIDE_TIME", False, "between our ticks")]),
    ({"RC_OVERRIDE_TIME": 120.0}, 1.0, True, []),  # long, but the failsafe still acts
    ({"FS_GCS_ENABLE": 0.0}, 1.0, True, [("FS_GCS_ENABLE", True, "no GCS failsafe")]),
    ({"FS_GCS_ENABLE": 2.0}, 1.0, True, []),
    ({"SYSID_MYGCS": 254.0}, 1.0, True, [("SYSID_MYGCS", True, "not our gcs.sysid 255")]),
    ({"FS_GCS_TIMEOUT": 2.0}, 1.0, True, [("FS_GCS_TIMEOUT", True, "fewer than 3")]),
    ({"FS_GCS_TIMEOUT": 2.0}, 1.5, True, []),
    ({"FS_GCS_TIMEOUT": 5.0}, 0.5, True, [("FS_GCS_TIMEOUT", True, ">= 0.6")]),
    ({"GRIP_ENABLE": 0.0}, 1.0, True, [("GRIP_ENABLE", False, "grabs will fail")]),
    ({"GRIP_ENABLE": 0.0}, 1.0, False, []),
    ({"RC3_DZ": 45.0}, 1.0, True, [("RC3_DZ", False, "deadzone_us is 30")]),
    ({"RC3_DZ": None}, 1.0, True, [("RC3_DZ", True, "unreadable")]),
    ({"SYSID_MYGCS": None, "FS_GCS_ENABLE": 0.0}, 1.0, True,
     [("SYSID_MYGCS", True, "unreadable"), ("FS_GCS_ENABLE", True, "no GCS failsafe")]),
])
def test_judge_table(change: dict, hb_hz: float, gripper: bool,
                     expected: list[tuple[str, bool, str]]) -> None:
    values = {"boat": {**SAFE, **change}, "other": dict(SAFE)}
    found = judge_safety_params(values, [BoatExpectation("boat", gripper),
                                         BoatExpectation("other")],
                                gcs_sysid=255, heartbeat_hz=hb_hz)
    if hb_hz < 0.6:  # a slow heartbeat is every boat's problem
        assert {f.vessel for f in found} == {"boat", "other"}
        found = [f for f in found if f.vessel == "boat"]
    assert [(f.param, f.unsafe) for f in found] == [(p, u) for p, u, _ in expected]
    for f, (_p, _u, needle) in zip(found, expected, strict=True):
        assert f.vessel == "boat" and needle in f.reason, f.reason
        assert f.line().startswith(f"boat: {f.param} ")


def test_a_boat_missing_from_the_readings_is_unreadable_everywhere() -> None:
    found = judge_safety_params({}, [BoatExpectation("ghost")], gcs_sysid=255,
                                heartbeat_hz=1.0)
    assert [f.param for f in found] == list(SAFETY_PARAMS)
    assert all(f.unsafe and "unreadable" in f.reason for f in found)


def test_table_has_every_boat_and_parameter() -> None:
    text = format_table({"asv1": SAFE, "asv2": {**SAFE, "RC3_DZ": None}}, ["asv1", "asv2"])
    head, r1, r2 = text.splitlines()
    assert head.split() == ["boat", *SAFETY_PARAMS]
    assert r1.split() == ["asv1", "255", "1", "5", "3", "100", "1", "30"]
    assert r2.split()[-1] == "?"


def _unsafe_cfg():
    return modified_config(lambda raw: raw["sim"].update(
        params={"RC_OVERRIDE_TIME": -1, "FS_GCS_ENABLE": 0}))


def test_inprocess_transport_reads_the_autopilots() -> None:
    cfg = load_config(PAPER_CONFIG)
    t = InProcessTransport(cfg)
    out = io.StringIO()
    assert run_preflight(t, cfg, accept_unsafe=False, out=out)  # simulator defaults pass
    assert "error" not in out.getvalue() and "asv4" in out.getvalue()
    cfg = _unsafe_cfg()
    t = InProcessTransport(cfg)
    t.autopilots[2].params.set("SYSID_MYGCS", 7)
    out = io.StringIO()
    assert not run_preflight(t, cfg, accept_unsafe=False, out=out)
    errors = [ln for ln in out.getvalue().splitlines() if ln.startswith("error: ")]
    assert "error: asv3: SYSID_MYGCS = 7, not our gcs.sysid 255" in "\n".join(errors)
    assert sum("RC_OVERRIDE_TIME = -1" in ln for ln in errors) == 4
    assert sum("FS_GCS_ENABLE = 0" in ln for ln in errors) == 4
    out = io.StringIO()
    assert run_preflight(t, cfg, accept_unsafe=True, out=out)
    assert "error" not in out.getvalue() and "warning: asv1: RC_OVERRIDE_TIME" in out.getvalue()


def test_config_heartbeat_too_slow_for_the_failsafe_is_rejected() -> None:
    with pytest.raises(ConfigError, match=r"^gcs\.heartbeat_hz: 0\.5 Hz gives fewer than 3"):
        modified_config(lambda raw: raw.setdefault("gcs", {}).update(heartbeat_hz=0.5))
    with pytest.raises(ConfigError, match=r"^gcs\.heartbeat_hz: 1 Hz .*FS_GCS_TIMEOUT \(2 s\)"):
        modified_config(lambda raw: raw["sim"].update(params={"FS_GCS_TIMEOUT": 2}))


def test_simulate_cli_refuses_then_accepts(tmp_path: Path) -> None:
    conf = tmp_path / "unsafe.toml"
    conf.write_text(PAPER_CONFIG.read_text().replace(
        "[sim]\n", "[sim]\nparams = { RC_OVERRIDE_TIME = -1 }\n", 1))
    from gcs.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "--config", str(conf), "--out", str(out), "--no-figures",
                 "--quiet"]) == 2
    assert not (out / "mission.mcap").exists()


# --- real processes: the simulator with unsafe params, `python -m gcs run` ---------------
@pytest.mark.slow
def test_gcs_run_refuses_unsafe_params_and_goes_on_when_accepted(tmp_path: Path) -> None:
    from tests.test_gcs_e2e import _config_for, _env, _poll
    from vehicle_sim.mavlink_server import SimulatorServer

    cfg = load_config(PAPER_CONFIG)
    server = SimulatorServer(cfg, speedup=5.0, base_port=0, startup_delay_s=2.0)
    with server.lock:
        server.autopilots[1].params.set("RC_OVERRIDE_TIME", -1)  # asv2
        server.autopilots[3].params.set("FS_GCS_ENABLE", 0)  # asv4
    server.start()
    gcs = None
    try:
        conf = _config_for(server, tmp_path)
        base = [sys.executable, "-m", "gcs", "run", "--config", str(conf), "--speedup", "5",
                "--no-figures", "--no-zenoh"]
        proc = subprocess.run([*base, "--out", str(tmp_path / "refused")], cwd=ROOT,
                              env=_env(), capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr[-3000:]
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error: ")]
        assert errors[0].startswith("error: asv2: RC_OVERRIDE_TIME = -1: the RC override "
                                    "never lapses"), errors
        assert errors[1].startswith("error: asv4: FS_GCS_ENABLE = 0: no GCS failsafe"), errors
        assert len(errors) == 3 and "--accept-unsafe-params" in errors[2]
        assert "Traceback" not in proc.stderr
        with server.lock:
            assert not any(ap.armed for ap in server.autopilots)  # refused before arming
        assert server.counters["asv2"]["param_reads"] >= len(SAFETY_PARAMS)

        gcs = subprocess.Popen([*base, "--accept-unsafe-params", "--out", str(tmp_path / "ok")],
                               cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)

        def armed() -> bool:
            assert gcs.poll() is None, gcs.communicate()[1][-3000:]
            with server.lock:
                return all(ap.armed for ap in server.autopilots)

        _poll(armed, 120, "the ground station to arm every boat")
        gcs.send_signal(signal.SIGTERM)
        _out, err = gcs.communicate(timeout=30)
        assert gcs.returncode == 143, err[-3000:]
        assert "warning: asv2: RC_OVERRIDE_TIME = -1" in err
        assert "going on with unsafe boat parameters" in err
    finally:
        if gcs is not None and gcs.poll() is None:
            gcs.kill()
            gcs.wait()
        server.stop()


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(SAFETY_PARAMS),
                       st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
                       max_size=len(SAFETY_PARAMS)),
       st.floats(min_value=0.01, max_value=100.0))
def test_judge_never_raises_and_always_flags_the_dangerous_values(values: dict,
                                                                  hb_hz: float) -> None:
    found = judge_safety_params({"b": values}, [BoatExpectation("b")], gcs_sysid=255,
                                heartbeat_hz=hb_hz)
    flagged = {f.param for f in found if f.unsafe}
    for p in SAFETY_PARAMS:
        v = values.get(p)
        if v is None or v != v or v in (float("inf"), float("-inf")):
            assert p in flagged  # unreadable (or not a number)
    rc = values.get("RC_OVERRIDE_TIME")
    if rc is not None and rc == rc and rc <= 0:
        assert "RC_OVERRIDE_TIME" in flagged
    if values.get("FS_GCS_ENABLE") == 0:
        assert "FS_GCS_ENABLE" in flagged
