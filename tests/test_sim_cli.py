"""``python -m vehicle_sim``: READY line, config errors, clean signal exit."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

try:
    from tests.test_sim_support import PAPER_TOML, REPO, Link
except ImportError:  # pragma: no cover
    from test_sim_support import PAPER_TOML, REPO, Link  # type: ignore[no-redef]


pytestmark = pytest.mark.integration


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", *args],
        cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _read_line(stream: object, timeout: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)  # type: ignore[arg-type]
    try:
        if not sel.select(timeout):
            raise AssertionError(f"no line within {timeout} s")
        return stream.readline()  # type: ignore[attr-defined]
    finally:
        sel.close()


@pytest.fixture
def sim() -> Iterator[subprocess.Popen[str]]:
    proc = _spawn("--config", str(PAPER_TOML), "--base-port", "0", "--startup-delay", "0.5",
                  "--speedup", "2")
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=10)


def test_ready_line_heartbeat_and_sigterm(sim: subprocess.Popen[str]) -> None:
    line = _read_line(sim.stdout, 20.0)
    assert line.startswith("READY ")
    ready = json.loads(line[len("READY "):])
    assert list(ready["vessels"]) == ["asv1", "asv2", "asv3", "asv4"]
    assert ready["host"] == "127.0.0.1"
    ports = [*ready["vessels"].values(), ready["tracker"]]
    assert len(set(ports)) == 5 and all(p > 0 for p in ports)
    link = Link(ready["vessels"]["asv3"], target=3)
    try:
        link.heartbeat()
        assert link.wait("HEARTBEAT", timeout=5).get_srcSystem() == 3
    finally:
        link.close()
    sim.send_signal(signal.SIGTERM)
    out, err = sim.communicate(timeout=10)
    assert sim.returncode == 0, err
    assert "Traceback" not in err


def test_sigint_exits_zero(sim: subprocess.Popen[str]) -> None:
    assert _read_line(sim.stdout, 20.0).startswith("READY ")
    sim.send_signal(signal.SIGINT)
    _, err = sim.communicate(timeout=10)
    assert sim.returncode == 0, err
    assert "Traceback" not in err


def test_duration_exits_by_itself() -> None:
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "vehicle_sim", "--config", str(PAPER_TOML), "--base-port", "0",
         "--duration", "2", "--speedup", "4"],
        cwd=REPO, env=_env(), capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("READY ")
    assert time.monotonic() - t0 < 15


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda t: t.replace("forward_thrust_limit_n = 500.0", "forward_thrust_limit_n = -5.0",
                             1), "vessels[0].forward_thrust_limit_n"),
        (lambda t: t.replace('startup_delay_s = 3.0', 'startup_delay_s = "soon"'),
         "sim.startup_delay_s"),
        (lambda t: t + "\n[bogus]\nx = 1\n", "bogus"),
    ],
)
def test_bad_config_one_line_exit_2(tmp_path: Path, edit: object, field: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(PAPER_TOML.read_text()))  # type: ignore[operator]
    proc = subprocess.run([sys.executable, "-m", "vehicle_sim", "--config", str(bad)],
                          cwd=REPO, env=_env(), capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: {field}:"), lines[0]
    assert proc.stdout == ""


def test_missing_config_file_exit_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "vehicle_sim", "--config", str(tmp_path / "nope.toml")],
        cwd=REPO, env=_env(), capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith("error: ")


def test_main_in_process_bad_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vehicle_sim.__main__ import main

    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert main(["--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
