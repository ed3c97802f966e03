from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs on a fresh clone with no example database: derandomise there so a run is
# reproducible (property tests still explore freely on developers' machines).
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER_CONFIG = ROOT / "configs" / "paper.toml"


@pytest.fixture
def paper_config_path() -> Path:
    return PAPER_CONFIG
