"""A large fleet's geometry monitor imports its neighbour search at start-up, not inside the
first control tick (a ~0.7 s import that made the first engagement tick at 240 vessels
seconds long); a small fleet never imports it (start-up stays quick)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import ROOT

_PROBE = """
import sys
import numpy as np
from controllers.contact_scoring import candidate_pairs, prepare_pair_search
n = {n}
prepare_pair_search(n)
after_prepare = "scipy.spatial" in sys.modules
candidate_pairs(np.random.default_rng(1).uniform(0, 100, (n, 2)), np.zeros(n, bool), 0.3)
print(after_prepare, "scipy.spatial" in sys.modules)
"""

pytestmark = pytest.mark.integration


def _probe(n: int) -> str:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(n=n)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120, check=True)
    return out.stdout.strip()


def test_a_large_fleet_imports_the_search_when_prepared() -> None:
    assert _probe(30) == "True True"


def test_a_small_fleet_never_imports_it() -> None:
    assert _probe(4) == "False False"


def test_the_mission_prepares_it() -> None:
    code = ("import sys; from tests.conftest import PAPER_CONFIG; "
            "from asv_interface.config import load_config; from gcs.mission import Mission; "
            "import dataclasses; cfg = load_config(PAPER_CONFIG); "
            "cfg = dataclasses.replace(cfg, vessels=tuple(cfg.vessels) * 8); "
            "Mission(cfg); print('scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.stdout.strip() == "True", out.stderr[-2000:]
