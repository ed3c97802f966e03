"""Every broken config or flag exits 2 with one line naming the field, never a traceback
(issue 10): a table of broken configs through ``load_config``, ``gcs run``, ``gcs demo``
and ``python -m vehicle_sim``, and a table of broken flags. The CLIs are called in-process
(their ``main``) for speed; a few cases also run as real processes."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from asv_interface.config import ConfigError, load_config
from gcs import cli
from tests.conftest import PAPER_CONFIG, ROOT
from vehicle_sim import __main__ as sim_main

pytestmark = pytest.mark.integration


BASE = PAPER_CONFIG.read_text()


def _v0(line: str) -> Callable[[str], str]:
    """Add a line to the first vessel."""
    return lambda t: t.replace("sysid = 1\n", f"sysid = 1\n{line}\n", 1)


def _in(section: str, line: str) -> Callable[[str], str]:
    """Add a line to a section."""
    return lambda t: t.replace(f"[{section}]\n", f"[{section}]\n{line}\n", 1)


def _sub(old: str, new: str) -> Callable[[str], str]:
    def f(t: str) -> str:
        assert old in t, old
        return t.replace(old, new, 1)
    return f


def _all_vessels(line: str) -> Callable[[str], str]:
    def f(t: str) -> str:
        for k in range(1, 5):
            t = t.replace(f"sysid = {k}\n", f"sysid = {k}\n{line}\n", 1)
        return t
    return f


def _curve(thrust: str, throttle: str) -> Callable[[str], str]:
    return _v0(f'throttle_map = {{ kind = "curve", thrust_points_n = {thrust}, '
               f"throttle_points = {throttle} }}")


# (id, edit of paper.toml, regex of the one line; it must name the field)
CONFIG_CASES: list[tuple[str, Callable[..., str], str]] = [
    ("curve-strings", _curve('["-300", "0", "500"]', "[-1.0, 0.0, 1.0]"),
     r"vessels\[0\]\.throttle_map\.thrust_points_n\[0\]: must be a finite number"),
    ("curve-nan", _curve("[-300.0, 0.0, 500.0]", "[-1.0, nan, 1.0]"),
     r"vessels\[0\]\.throttle_map\.throttle_points\[1\]: must be a finite number"),
    ("curve-bool", _curve("[-300.0, 0.0, true]", "[-1.0, 0.0, 1.0]"),
     r"vessels\[0\]\.throttle_map\.thrust_points_n\[2\]"),
    ("curve-inverted", _curve("[-300.0, 0.0, 500.0]", "[1.0, 0.0, -1.0]"),
     r"vessels\[0\]\.throttle_map\.throttle_points: must increase with thrust"),
    ("connection-no-port", _v0('connection = "udpout:127.0.0.1"'),
     r"vessels\[0\]\.connection: .*expected host:port"),
    ("connection-port-range", _v0('connection = "udpout:127.0.0.1:99999"'),
     r"vessels\[0\]\.connection: .*port must be in"),
    ("connection-bad-host", _v0('connection = "udpout:not a host:14550"'),
     r"vessels\[0\]\.connection: .*not an IP address or host name"),
    ("connection-bad-baud", _v0('connection = "/dev/ttyUSB0,fast"'),
     r"vessels\[0\]\.connection: .*baud rate"),
    ("tracker-bogus", _in("object", 'tracker_connection = "bogus"'),
     r"object\.tracker_connection: 'bogus': not a connection"),
    ("sim-host-garbage", _sub('host = "127.0.0.1"', 'host = "no such host!"'),
     r"sim\.host: 'no such host!' is not an IP address"),
    ("sim-host-with-port", _sub('host = "127.0.0.1"', 'host = "127.0.0.1:80"'),
     r"sim\.host: '127\.0\.0\.1:80' is not an IP address"),
    ("sim-base-port", _sub("base_port = 14550", "base_port = 70000"),
     r"sim\.base_port: must be <= 65000"),
    ("bus-listen-no-proto", _in("bus", 'listen = ["127.0.0.1:7447"]'),
     r"bus\.listen\[0\]: .*expected PROTOCOL/HOST:PORT"),
    ("bus-listen-proto", _in("bus", 'listen = ["pigeon/127.0.0.1:7447"]'),
     r"bus\.listen\[0\]: .*protocol 'pigeon'"),
    ("bus-listen-open", _in("bus", 'listen = ["tcp/0.0.0.0:7447"]'),
     r"bus\.listen\[0\]: .*beyond loopback without authentication"),
    ("bus-listen-tls-no-cert", _in("bus", 'listen = ["tls/127.0.0.1:7447"]'),
     r"bus\.listen\[0\]: a tls/ endpoint needs"),
    ("bus-connect-port", _in("bus", 'connect = ["tcp/127.0.0.1:123456"]'),
     r"bus\.connect\[0\]: .*port must be in"),
    ("bus-remote-goals-type", _in("bus", 'remote_goals = "yes"'),
     r"bus\.remote_goals: must be true or false"),
    ("bus-auth-half", _in("bus", 'auth_user = "ops"'),
     r"bus\.auth_user: give auth_user and auth_password_file together"),
    ("bus-prefix-wild", _sub('prefix = "swarm"', 'prefix = "swarm/*"'),
     r"bus\.prefix: must be a plain key expression"),
    ("bus-password-file-missing", _in("bus", 'auth_password_file = "nope.pw"'),
     r"bus\.auth_password_file: no such file"),
    ("same-udpin-port", _all_vessels('connection = "udpin:0.0.0.0:14560"'),
     r"vessels\[1\]\.connection: UDP port 14560 is also bound by vessels\[0\]\.connection"),
    ("signing-key-missing", _v0('signing_key_file = "keys/none.key"'),
     r"vessels\[0\]\.signing_key_file: no such file"),
    ("signing-key-garbage", _v0('signing_key_file = "garbage.key"'),
     r"vessels\[0\]\.signing_key_file: .*not a key file"),
    ("tracker-key-missing", _in("object", 'tracker_signing_key_file = "t.key"'),
     r"object\.tracker_signing_key_file: no such file"),
    ("udp-peer", _v0('udp_peer = "somewhere"'),
     r"vessels\[0\]\.udp_peer: .*expected host:port"),
    ("tracker-udp-peer", _in("object", 'tracker_udp_peer = "1.2.3.4:0"'),
     r"object\.tracker_udp_peer: .*port must be in"),
    ("waypoint-1e6", _sub("position_m = [-5.0, -10.0]", "position_m = [1e6, -10.0]"),
     r"mission\.waypoints\[0\]\.position_m: outside the operating area"),
    ("waypoint-1e308", _sub("position_m = [-5.0, -10.0]", "position_m = [1e308, -10.0]"),
     r"mission\.waypoints\[0\]\.position_m: outside the operating area"),
    ("waypoint-heading-nan", _sub("heading_deg = 180.0 }", "heading_deg = nan }"),
     r"mission\.waypoints\[0\]\.heading_deg: must be a finite number"),
    ("area-polygon", _in("mission", "operating_area_polygon_m = [[0, 0], [1, 1]]"),
     r"mission\.operating_area_polygon_m: must be a list of >= 3"),
    ("area-polygon-excludes-goal",
     _in("mission", "operating_area_polygon_m = [[0, 0], [30, 0], [30, 30], [0, 30]]"),
     r"mission\.waypoints\[0\]\.position_m: outside the operating area \(mission\."
     r"operating_area_polygon_m\)"),
    ("area-radius", _in("mission", "operating_area_radius_m = -1.0"),
     r"mission\.operating_area_radius_m: must be > 0"),
    ("max-goal-waypoints", _in("mission", "max_goal_waypoints = 0"),
     r"mission\.max_goal_waypoints: must be >= 1"),
    ("dt-nan", _sub("dt_s = 0.01", "dt_s = nan"), r"mission\.dt_s: must be a finite number"),
    ("gcs-sysid", _sub("sysid = 255", "sysid = 0"), r"gcs\.sysid: must be >= 1"),
    ("vessel-sysid", _sub("sysid = 1\n", "sysid = 300\n"), r"vessels\[0\]\.sysid: must be <= 254"),
]


def _write(tmp_path: Path, edit: Callable[[str], str]) -> Path:
    (tmp_path / "garbage.key").write_text("this is not a key\n")
    p = tmp_path / "bad.toml"
    p.write_text(edit(BASE))
    return p


def _one_line(call: Callable[[], int | None]) -> tuple[int, str]:
    err = io.StringIO()
    code: int | None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = call()
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    text = err.getvalue()
    assert "Traceback" not in text, text
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    return int(code or 0), lines[0]


def test_the_table_is_big_enough() -> None:
    assert len(CONFIG_CASES) >= 30 and len(FLAG_CASES) >= 10


@pytest.mark.parametrize(("label", "edit", "pattern"), CONFIG_CASES,
                         ids=[c[0] for c in CONFIG_CASES])
def test_broken_config_everywhere(tmp_path: Path, label: str, edit: Callable[[str], str],
                                  pattern: str) -> None:
    bad = _write(tmp_path, edit)
    with pytest.raises(ConfigError, match=pattern):
        load_config(bad)
    out = str(tmp_path / "out")
    entry_points: list[tuple[str, Callable[[], int | None]]] = [
        ("gcs run", lambda: cli.main(["run", "--config", str(bad), "--out", out])),
        ("gcs demo", lambda: cli.main(["demo", "--config", str(bad), "--out", out])),
        ("vehicle_sim", lambda: sim_main.main(["--config", str(bad), "--base-port", "0"])),
    ]
    for what, call in entry_points:
        code, line = _one_line(call)
        assert code == 2, (what, line)
        assert re.search(pattern, line), (what, line)
        assert line.startswith("error: "), (what, line)


P = str(PAPER_CONFIG)
# (id, argv, "gcs" | "sim", regex naming the flag)
FLAG_CASES: list[tuple[str, list[str], str, str]] = [
    ("run-speedup-0", ["run", "--config", P, "--speedup", "0"], "gcs", r"--speedup: must be"),
    ("run-speedup-neg", ["run", "--config", P, "--speedup", "-2"], "gcs", r"--speedup: must be"),
    ("run-speedup-nan", ["run", "--config", P, "--speedup", "nan"], "gcs", r"--speedup: must"),
    ("run-speedup-inf", ["run", "--config", P, "--speedup", "inf"], "gcs", r"--speedup: must"),
    ("run-speedup-word", ["run", "--config", P, "--speedup", "fast"], "gcs",
     r"argument --speedup: invalid float value"),
    ("demo-speedup-nan", ["demo", "--speedup", "nan"], "gcs", r"--speedup: must be"),
    ("demo-speedup-0", ["demo", "--speedup", "0"], "gcs", r"--speedup: must be"),
    ("demo-startup-delay", ["demo", "--startup-delay", "-1"], "gcs", r"--startup-delay: must"),
    ("goal-far", ["goal", "--position", "1e6", "0", "--heading-deg", "0"], "gcs",
     r"waypoints\[0\]\.position_m: outside the operating area"),
    ("goal-heading", ["goal", "--position", "1", "0", "--heading-deg", "1e308"], "gcs",
     r"waypoints\[0\]\.heading_deg: must be within"),
    ("goal-connect", ["goal", "--position", "1", "0", "--heading-deg", "0", "--connect",
                      "localhost"], "gcs", r"--connect: .*expected PROTOCOL/HOST:PORT"),
    ("keys-no-file", ["keys", "id", "/nonexistent/k.key"], "gcs", r"cannot read key file"),
    ("sim-speedup-nan", ["--config", P, "--speedup", "nan"], "sim", r"--speedup: must be"),
    ("sim-speedup-inf", ["--config", P, "--speedup", "inf"], "sim", r"--speedup: must be"),
    ("sim-speedup-0", ["--config", P, "--speedup", "0"], "sim", r"--speedup: must be"),
    ("sim-host", ["--config", P, "--host", "not a host"], "sim", r"--host: 'not a host'"),
    ("sim-duration", ["--config", P, "--duration", "nan"], "sim", r"--duration: must be"),
    ("sim-base-port", ["--config", P, "--base-port", "70000"], "sim", r"--base-port: must be"),
    ("sim-startup-delay", ["--config", P, "--startup-delay", "nan"], "sim",
     r"--startup-delay: must be"),
    ("sim-no-config", ["--speedup", "2"], "sim", r"the following arguments are required: "
                                                 r"--config"),
]


@pytest.mark.parametrize(("label", "argv", "prog", "pattern"), FLAG_CASES,
                         ids=[c[0] for c in FLAG_CASES])
def test_broken_flag(label: str, argv: list[str], prog: str, pattern: str) -> None:
    main = cli.main if prog == "gcs" else sim_main.main
    code, line = _one_line(lambda: main(argv))
    assert code == 2, line
    assert re.search(pattern, line), line


@pytest.mark.parametrize("argv", [
    ["-m", "gcs", "run", "--config", P, "--speedup", "nan"],
    ["-m", "gcs", "demo", "--speedup", "nan"],
    ["-m", "vehicle_sim", "--config", "{bad}"],
    ["-m", "gcs", "run", "--config", "{bad}"],
], ids=["run-nan", "demo-nan", "sim-bad-config", "run-bad-config"])
def test_real_processes_exit_2_with_one_line(tmp_path: Path, argv: list[str]) -> None:
    bad = _write(tmp_path, CONFIG_CASES[1][1])  # NaN in a throttle curve
    args = [a.replace("{bad}", str(bad)) for a in argv]
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
