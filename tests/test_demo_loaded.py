"""The demo succeeds over UDP while every core is kept busy by other processes (issue 8).

Everything asserted is simulation time or outcome; the wall clock only bounds the run. At
speedup 3 (the ground station must keep 60 control ticks per wall second); speedup 10
under load is measured by bench/bench_demo_loaded.py (BENCHMARKS.md section 6), where it
does not always succeed yet.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = [pytest.mark.slow, pytest.mark.integration]


@pytest.mark.parametrize("speedup", [3.0])
def test_demo_succeeds_on_a_loaded_machine(tmp_path, busy_cores, speedup: float) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "demo", "--config", str(PAPER_CONFIG), "--speedup",
         str(speedup), "--out", str(out), "--no-figures", "--no-zenoh"],
        cwd=ROOT, capture_output=True, text=True, timeout=280,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    summary = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 0 and summary["success"], (
        summary.get("failure"), proc.stderr[-2000:])
    assert all(summary["engagement"]["latched"])
    assert summary["engagement"]["max_hull_intrusion_m"] <= 0.0
