from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


@pytest.fixture(scope="module")
def discard_transport() -> Iterator[Any]:
    """The paper mission's MavlinkFleetTransport with every link pointed at the discard port
    (udpout:127.0.0.1:9): what the ground station sends, with nobody answering. One per
    module; closed after it (links and command workers: no thread outlives the module)."""
    from asv_interface.config import load_config
    from gcs.transport_mavlink import MavlinkFleetTransport

    cfg = load_config(PAPER_CONFIG)
    t = MavlinkFleetTransport(cfg, connections={v.name: "udpout:127.0.0.1:9"
                                                for v in cfg.vessels},
                              tracker_connection="udpout:127.0.0.1:9")
    try:
        yield t
    finally:
        t.close()


def _burn() -> None:  # pragma: no cover - runs in a child process
    while True:
        pass


@pytest.fixture
def busy_cores():
    """Keep every core busy (one spinning process per core) for the test's duration: the
    UDP/process tests must pass on a loaded machine. The spinners are killed on any exit."""
    import multiprocessing as mp

    procs = [mp.get_context("spawn").Process(target=_burn, daemon=True)
             for _ in range(os.cpu_count() or 2)]
    for p in procs:
        p.start()
    try:
        yield len(procs)
    finally:
        for p in procs:
            p.kill()
            p.join(5)
