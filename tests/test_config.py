"""A bad config names the field and the problem, exits 2, prints one line, no traceback."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from asv_interface.config import ConfigError, load_config
from tests.conftest import PAPER_CONFIG, ROOT

pytestmark = pytest.mark.integration


BASE = PAPER_CONFIG.read_text()


def _variant(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def _drop_vessels(text: str, keep: int) -> str:
    head, *vessels = text.split("[[vessels]]")
    return head + "".join("[[vessels]]" + v for v in vessels[:keep])


CASES = [
    ("missing field", lambda t: t.replace("mass_kg = 1000.0", ""), r"object\.mass_kg: missing"),
    ("negative mass", lambda t: t.replace("mass_kg = 1000.0", "mass_kg = -5.0"),
     r"object\.mass_kg: must be > 0"),
    ("two vessels", lambda t: _drop_vessels(t, 2), r"vessels: 2 given, need at least 3"),
    ("non-convex hull",
     lambda t: t.replace("hull_vertices_m = [[1.5, -1.0], [1.5, 1.0], [-1.5, 1.0], [-1.5, -1.0]]",
                         "hull_vertices_m = [[1.5, -1.0], [1.5, 1.0], [0.0, 0.2], [-1.5, 1.0], "
                         "[-1.5, -1.0]]"),
     r"object\.hull_vertices_m: hull is not strictly convex"),
    ("negative thrust limit",
     lambda t: t.replace("forward_thrust_limit_n = 250.0", "forward_thrust_limit_n = -1.0", 1),
     r"vessels\[2\]\.forward_thrust_limit_n: must be > 0"),
    ("unknown allocator", lambda t: t.replace('allocator = "paper"', 'allocator = "magic"'),
     r"manipulation\.allocator: must be one of"),
    ("typo field", lambda t: t.replace("K_p = 10.0", "K_pp = 10.0"),
     r"manipulation\.K_pp: unknown field"),
    ("not toml", lambda t: t + "\n[[[", r"not valid TOML"),
    ("misspelt angle", lambda t: t.replace("heading_tolerance_deg", "heading_tolerence_deg"),
     r"engagement\.heading_tolerence_deg: unknown field"),
    ("throttle curve not through zero",
     lambda t: t.replace('sysid = 1\n', 'sysid = 1\nthrottle_map = { kind = "curve", '
                         'thrust_points_n = [-300.0, 500.0], throttle_points = [-1.0, 1.0] }\n',
                         1),
     r"vessels\[0\]\.throttle_map\.throttle_points: the curve must pass through"),
    ("vessel inside hull",
     lambda t: t.replace("start_position_m = [10.0, -0.1]", "start_position_m = [0.5, 0.0]"),
     r"vessels\[0\]\.start_position_m: inside the object's hull"),
]


@pytest.mark.parametrize(("label", "edit", "pattern"), CASES, ids=[c[0] for c in CASES])
def test_bad_config_names_the_field(tmp_path: Path, label: str, edit, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(_variant(tmp_path, edit(BASE)))


@pytest.mark.parametrize(("label", "edit", "pattern"), CASES[:4], ids=[c[0] for c in CASES[:4]])
def test_cli_exits_2_with_one_line(tmp_path: Path, label: str, edit, pattern: str) -> None:
    bad = _variant(tmp_path, edit(BASE))
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "simulate", "--config", str(bad), "--out",
         str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert re.search(pattern, lines[0])
    assert "Traceback" not in proc.stderr


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "nope.toml")


def test_paper_config_matches_section_iv() -> None:
    cfg = load_config(PAPER_CONFIG)
    assert len(cfg.vessels) == 4
    assert [v.forward_thrust_limit_n for v in cfg.vessels] == [500, 500, 250, 250]
    assert [v.reverse_thrust_limit_n for v in cfg.vessels] == [300, 300, 300, 300]
    assert cfg.vessels[3].start_pose_world[2] == pytest.approx(3.141592653589793 + 0.1)
    assert cfg.object.mass_kg == 1000 and cfg.object.inertia_kg_m2 == 1083
    assert cfg.mission.waypoints_world[0] == pytest.approx([-5, -10, 3.141592653589793])
    m = cfg.manipulation
    assert (m.K_p, m.K_v, m.K_ptheta, m.K_vtheta, m.null_space_gain_K_N) == (10, 10, 10, 10, 1)


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_config_loads(path: Path) -> None:
    cfg = load_config(path)
    assert len(cfg.vessels) >= 3
