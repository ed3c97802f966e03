"""In-process link health follows the MAVLink transport's rule: a vessel's link is lost once
its newest telemetry is older than gcs.link_timeout_s of mission time (a dead radio, or a
telemetry latency longer than that), not sooner and not never."""

from __future__ import annotations

import pytest

from asv_interface.config import load_config
from gcs.transport_inproc import InProcessTransport
from tests.conftest import PAPER_CONFIG


def test_a_killed_radio_is_lost_after_the_link_timeout() -> None:
    cfg = load_config(PAPER_CONFIG)
    timeout_s = cfg.gcs.link_timeout_s
    t = InProcessTransport(cfg, faults=["kill:asv2@t=1"])
    seen: list[tuple[float, bool, float]] = []
    while t.now_s < 1.0 + timeout_s + 1.0:
        v = t.observe().vessels[1]
        seen.append((t.now_s, v.link_healthy, v.telemetry_age_s))
        t.advance(0.05)
    before = [s for s in seen if s[0] < 1.0]
    assert before and all(ok and age == 0.0 for _t, ok, age in before)
    lost = [s for s in seen if not s[1]]
    assert lost, seen
    # still healthy while the last telemetry is young; lost from the first tick it is too old
    assert all(age > timeout_s for _t, _ok, age in lost)
    assert all(ok for _t, ok, age in seen if age <= timeout_s)
    assert lost[0][0] == pytest.approx(1.0 + timeout_s, abs=0.06)
    ages = [age for _t, _ok, age in seen if _t >= 1.0]
    assert ages == sorted(ages)  # ageing, never refreshed
    others = t.observe().vessels
    assert all(v.link_healthy for k, v in enumerate(others) if k != 1)


@pytest.mark.parametrize(("latency_s", "healthy"), [(0.5, True), (2.0, False)])
def test_telemetry_latency_ages_every_link(latency_s: float, healthy: bool) -> None:
    cfg = load_config(PAPER_CONFIG)
    t = InProcessTransport(cfg, telemetry_latency_s=latency_s)
    for _ in range(int(round((latency_s + 0.5) / 0.05))):
        t.observe()
        t.advance(0.05)
    state = t.observe()
    assert cfg.gcs.link_timeout_s == 1.5
    for v in state.vessels:
        assert v.telemetry_age_s == pytest.approx(latency_s, abs=0.011)
        assert v.link_healthy is healthy
