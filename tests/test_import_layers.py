"""Layers that only point down (issue 13): controllers <- asv_interface <- gcs, vehicle_sim.

Every import of every module (top level and inside functions), read with ``ast``:
``controllers`` imports nothing of ours but itself; ``asv_interface`` neither ``gcs`` nor
``vehicle_sim``; ``vehicle_sim`` never ``gcs``; ``gcs`` imports ``vehicle_sim`` only in its
in-process transport (the adapter that builds the simulated world).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parent.parent
#: package -> the packages of ours it must not import
FORBIDDEN = {
    "controllers": ("asv_interface", "gcs", "vehicle_sim"),
    "asv_interface": ("gcs", "vehicle_sim"),
    "vehicle_sim": ("gcs",),
    "gcs": ("vehicle_sim",),
}
ALLOWED = {("gcs/transport_inproc.py", "vehicle_sim")}


def _imported_packages(path: Path) -> list[tuple[int, str]]:
    """(line, top-level package) of every absolute import in the file, nested ones too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(
                node.func, "id", "")) in ("import_module", "__import__") and node.args:
            arg = node.args[0]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                out.append((node.lineno, arg.value.split(".")[0]))
    return out


def _violations() -> list[str]:
    bad = []
    for package, forbidden in FORBIDDEN.items():
        files = sorted((ROOT / package).rglob("*.py"))
        assert files, package
        for path in files:
            rel = path.relative_to(ROOT).as_posix()
            for line, imported in _imported_packages(path):
                if imported in forbidden and (rel, imported) not in ALLOWED:
                    bad.append(f"{rel}:{line} imports {imported}")
    return bad


def test_layers_only_point_down() -> None:
    assert _violations() == []


def test_the_checker_sees_nested_imports(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("import os\ndef g():\n    from gcs.config import x\n"
                 "    import vehicle_sim.world\n")
    assert [p for _, p in _imported_packages(f)] == ["os", "gcs", "vehicle_sim"]


@pytest.mark.parametrize("module", ["vehicle_sim.mavlink_server", "vehicle_sim.__main__",
                                    "vehicle_sim.netem", "asv_interface.config"])
def test_importing_the_simulator_loads_no_ground_station(module: str) -> None:
    code = (f"import sys, {module}\n"
            "bad = sorted(m for m in sys.modules if m == 'gcs' or m.startswith('gcs.'))\n"
            "print(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


def test_importing_the_neutral_layer_loads_neither_side() -> None:
    code = ("import sys, asv_interface.config, asv_interface.frames, asv_interface.signing\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'gcs', 'vehicle_sim'}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
