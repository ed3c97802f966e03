"""The two test layers stay honest (issue 13): ``-m "not integration"`` is the fast layer,
so every test module that opens sockets or starts processes must be marked
``integration`` at module level (``pytestmark``), and the markers must be registered.
(Whole-mission, simulator-scenario and benchmark runs are marked ``integration`` too, by
hand: they take seconds each; see README "Tests".)"""

from __future__ import annotations

import ast
import tomllib

from tests.conftest import ROOT

TESTS = ROOT / "tests"
# importing one of these modules, or one of these names from anywhere, means the module
# opens sockets or starts processes
NETWORK_MODULES = {"subprocess", "socket", "zenoh", "pymavlink.mavutil"}
NETWORK_NAMES = {
    "subprocess", "socket", "mavutil", "SimulatorServer", "SimulatorProcess",
    "MavlinkFleetTransport", "FakeAutopilot", "TelemetryBus", "open_session",
    "open_mavlink2", "running_server", "NetemRelay", "UdpMission", "start_attacker",
}
# conftest fixtures that do the same
NETWORK_FIXTURES = {"discard_transport", "busy_cores"}


def _registered_markers() -> set[str]:
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return {m.split(":")[0].strip() for m in conf["tool"]["pytest"]["ini_options"]["markers"]}


def _network_imports(tree: ast.Module) -> set[str]:
    """What a module imports (anywhere, also inside functions), or which fixtures it asks
    for, that open sockets or start processes."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            found |= {a.arg for a in node.args.args if a.arg in NETWORK_FIXTURES}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in NETWORK_MODULES}
        elif isinstance(node, ast.ImportFrom):
            if node.module in NETWORK_MODULES:
                found.add(node.module)
            found |= {a.name for a in node.names if a.name in NETWORK_NAMES}
    return found


def _module_marks(tree: ast.Module) -> set[str]:
    """The ``pytest.mark.X`` names of the module's ``pytestmark``."""
    marks: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets):
            for sub in ast.walk(node.value):
                if (isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Attribute)
                        and sub.value.attr == "mark"):
                    marks.add(sub.attr)
    return marks


def _has_tests(tree: ast.Module) -> bool:
    return any(isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
               and n.name.startswith(("test", "Test")) for n in tree.body)


def test_markers_are_registered() -> None:
    assert {"slow", "integration"} <= _registered_markers()


def test_every_socket_or_process_module_is_marked_integration() -> None:
    unmarked = {}
    for path in sorted(TESTS.glob("test_*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        if not _has_tests(tree):
            continue
        uses = _network_imports(tree)
        if uses and "integration" not in _module_marks(tree):
            unmarked[path.name] = sorted(uses)
    assert not unmarked, (
        "modules that open sockets / start processes but are not marked "
        f"pytestmark = pytest.mark.integration: {unmarked}")


def test_the_check_sees_nested_imports_and_list_marks() -> None:
    tree = ast.parse("import pytest\npytestmark = [pytest.mark.slow, pytest.mark.integration]\n"
                     "def test_x(discard_transport):\n"
                     "    from tests.test_link_fakes import FakeAutopilot\n")
    assert _network_imports(tree) == {"FakeAutopilot", "discard_transport"}
    assert _module_marks(tree) == {"slow", "integration"}
    assert _network_imports(ast.parse("import numpy as np\n")) == set()
