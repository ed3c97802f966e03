"""Both command lines say their version and configure logging (issue 13)."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from asv_interface.cli_common import configure_logging, package_version
from tests.conftest import ROOT

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("module", ["gcs", "vehicle_sim"])
def test_version(module: str) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--version"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert out.stdout.strip() == f"python -m {module} {package_version()}"


@pytest.mark.parametrize("script", ["swarm-gcs", "swarm-vehicle-sim"])
def test_installed_scripts_name_themselves(script: str) -> None:
    """The console scripts (pyproject [project.scripts]) say their own name, not
    ``python -m ...``, in --version and --help."""
    exe = Path(sys.executable).parent / script
    if not exe.exists():
        pytest.skip(f"{script} is not installed next to {sys.executable}")
    version = subprocess.run([str(exe), "--version"], cwd=ROOT, capture_output=True,
                             text=True, timeout=60)
    assert version.returncode == 0
    assert version.stdout.strip() == f"{script} {package_version()}"
    helped = subprocess.run([str(exe), "--help"], cwd=ROOT, capture_output=True, text=True,
                            timeout=60)
    assert helped.returncode == 0 and helped.stdout.startswith(f"usage: {script} ")


def test_bad_log_level_is_a_usage_error() -> None:
    out = subprocess.run([sys.executable, "-m", "gcs", "--log-level", "loud", "summary", "x"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--log-level" in out.stderr and "Traceback" not in out.stderr


def test_configured_logging_reaches_stderr_from_the_level_up(capsys) -> None:
    configure_logging("info")
    try:
        logging.getLogger("gcs.transport_mavlink").info("asv1: link back after silence")
        logging.getLogger("gcs.transport_mavlink").debug("not shown")
        err = capsys.readouterr().err
        assert "INFO gcs.transport_mavlink: asv1: link back after silence" in err
        assert "not shown" not in err
    finally:
        configure_logging("warning")
