from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER_CONFIG = ROOT / "configs" / "paper.toml"


@pytest.fixture
def paper_config_path() -> Path:
    return PAPER_CONFIG
