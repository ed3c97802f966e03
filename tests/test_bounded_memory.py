"""The mission's memory is bounded (issue 11): its per-tick log and its events have fixed
caps however long it runs, every tick still reaches the recording, and the summary's
numbers do not depend on the history that was thinned out."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from asv_interface.config import load_config
from gcs.history import DecimatedHistory, EventLog
from gcs.mission import Mission, MissionEvent, MissionLog
from gcs.recorder import McapRecorder
from gcs.replay import read_mission
from gcs.run_outputs import RunRecorder
from gcs.runner import run_mission
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG

pytestmark = pytest.mark.integration


CAP = 128
EVENTS_CAP = 40


@given(cap=st.integers(2, 64), n=st.integers(0, 3000))
def test_decimated_history_is_capped_even_and_ends_with_the_newest(cap: int, n: int) -> None:
    h: DecimatedHistory[int] = DecimatedHistory(cap)
    for k in range(n):
        h.append(k)
    rows = h.rows()
    assert len(rows) <= cap + 1
    if n:
        assert rows[-1] == n - 1 and rows[0] == 0
        kept = rows[:-1] if (n - 1) % h.stride else rows
        assert all(k % h.stride == 0 for k in kept)  # evenly spaced
        assert kept == list(range(0, n, h.stride))
    if n <= cap:
        assert rows == list(range(n))  # exact below the cap


def test_event_log_is_capped_and_counts_every_kind() -> None:
    log: EventLog[MissionEvent] = EventLog(cap=EVENTS_CAP)
    for k in range(10_000):
        log.append(MissionEvent(float(k), "hold" if k % 2 else "unsettled", f"e{k}"))
    assert len(log) == EVENTS_CAP and log.total == 10_000
    assert log.counts == {"hold": 5000, "unsettled": 5000}
    assert [e.text for e in log.since(9_998)] == ["e9998", "e9999"]
    assert log.since(0)[0].text == f"e{10_000 - EVENTS_CAP}"  # the dropped ones are gone
    assert log.since(10_000) == []


def _long_run(seconds: float, tmp: Path | None = None) -> tuple[Mission, Path | None]:
    """The paper's mission held at the target for ``seconds`` of mission time, with small
    caps so that the history is thinned within a short test."""
    cfg = load_config(PAPER_CONFIG)
    cfg = dataclasses.replace(cfg, mission=dataclasses.replace(
        cfg.mission, max_duration_s=seconds, settle_hold_s=seconds))
    mission = Mission(cfg)
    mission.log = MissionLog(cap=CAP)
    mission.events = EventLog(cap=EVENTS_CAP)
    if tmp is None:
        run_mission(mission, InProcessTransport(cfg))
        return mission, None
    path = tmp / "mission.mcap"
    with RunRecorder(McapRecorder(path, metadata={"config": cfg.raw}), mission) as rec:
        run_mission(mission, InProcessTransport(cfg), recorder=rec)
    return mission, path


def _size(mission: Mission) -> int:
    return len(pickle.dumps((mission.log, list(mission.events))))


def test_twice_as_long_a_mission_keeps_the_same_memory(tmp_path: Path) -> None:
    short, path = _long_run(50.0, tmp_path)
    long, _ = _long_run(100.0)
    for m in (short, long):
        assert m.log.ticks.count > 4 * CAP and m.log.manip.count > 2 * CAP  # thinned
        assert len(m.log.ticks) <= CAP + 1 and len(m.log.manip) <= CAP + 1
        assert len(m.log.recent_ticks) <= m.log.recent_ticks.maxlen
        assert len(m.events) <= EVENTS_CAP
    assert long.log.ticks.count > 1.9 * short.log.ticks.count
    # the mission's structures do not grow with its length
    assert _size(long) <= 1.25 * _size(short), (_size(short), _size(long))
    # ... while every tick went to the recording
    assert path is not None
    rec = read_mission(path)
    assert len(rec.analysis) == short.log.ticks.count
    assert len(rec.manip) == short.log.manip.count
    assert len(rec.events) == short.events.total
    # the summary's running values are those of the full history (from the recording)
    s = short.summary()
    last = next(r["object_pose"] for r in reversed(rec.analysis)
                if r["object_pose"] and None not in r["object_pose"])
    err = np.asarray(s["manipulation"]["final_error"])
    target = short.waypoints[-1]
    assert np.allclose(err[:2], target[:2] - np.asarray(last[:2]), atol=1e-9)
    scales = np.array([r["scale"] for r in rec.manip])
    assert s["manipulation"]["saturated_fraction"] == float(np.mean(scales < 1 - 1e-9))
