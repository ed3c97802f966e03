"""Faults over real sockets and processes: the bundled simulator (a child process, faults
from its config's ``[sim] faults``) and ``python -m gcs demo``. The in-process versions
are tests/test_faults_degraded.py and tests/test_sim_faults.py.

The faults fire on simulation time (``latched+S``: S seconds after every boat latched), so
they land in the manipulation however loaded the machine is."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.integration]

FIVE_BOATS = ROOT / "configs" / "five_boats.toml"


def _with_faults(tmp_path: Path, base: Path, faults: list[str]) -> Path:
    text = base.read_text()
    assert "\n[sim]\n" in text
    text = text.replace("\n[sim]\n", f"\n[sim]\nfaults = {json.dumps(faults)}\n", 1)
    p = tmp_path / f"faulty_{base.name}"
    p.write_text(text)
    return p


def _demo(conf: Path, out: Path, speedup: float = 4.0) -> tuple[subprocess.CompletedProcess,
                                                                 dict]:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "demo", "--config", str(conf), "--speedup", str(speedup),
         "--out", str(out), "--no-figures", "--no-zenoh"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
        env={**os.environ, "PYTHONUNBUFFERED": "1",
             "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")})
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc, json.loads((out / "summary.json").read_text())


def test_five_boats_one_radio_killed_mid_move_finish_with_four(tmp_path: Path) -> None:
    conf = _with_faults(tmp_path, FIVE_BOATS, ["kill:asv5@latched+2"])
    proc, s = _demo(conf, tmp_path / "run")
    assert proc.returncode == 0 and s["success"], (s.get("failure"), proc.stderr[-3000:])
    assert list(s["manipulation"]["dropped"]) == ["asv5"]


def test_a_boat_rebooting_mid_move_is_noticed_and_left_out(tmp_path: Path) -> None:
    conf = _with_faults(tmp_path, FIVE_BOATS, ["reboot:asv2@latched+2"])
    proc, s = _demo(conf, tmp_path / "run")
    assert re.search(r"asv2:? rebooted", proc.stderr), proc.stderr[-3000:]  # clock went back
    assert proc.returncode == 0 and s["success"], (s.get("failure"), proc.stderr[-3000:])
    assert "asv2" in s["manipulation"]["dropped"]
    # noticed within 1 s (mission time = the simulator's clock) of its first message after
    # the reboot: the first tick on which its telemetry is fresh again after the silence
    from gcs.replay import read_mission

    rec = read_mission(tmp_path / "run" / "mission.mcap")
    reboot = [e for e in rec.events if e.get("kind") == "rebooted" and e.get("vessel") == "asv2"]
    assert reboot, [e.get("text") for e in rec.events][-30:]
    t_reboot = float(reboot[0]["time_s"])
    ages = [(st.time_s, st.vessels[1].telemetry_age_s) for st, _c, _p, _x in rec.ticks]
    silent_from = next(t for t, age in ages if age > 1.0 and t < t_reboot)
    back = next(t for t, age in ages if t > silent_from and age < 0.5)
    assert back - 1e-6 <= t_reboot <= back + 1.0, (silent_from, back, t_reboot)
