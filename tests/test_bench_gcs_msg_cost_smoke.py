"""Smoke test of bench/gcs_msg_cost.py: four vessels in process over real UDP sockets,
one round; every case is measured (no timing assertions: the machine may be busy)."""

from __future__ import annotations

import pytest

from tests.bench_support import load_bench

pytestmark = pytest.mark.integration


def test_gcs_msg_cost_one_round() -> None:
    bench = load_bench("gcs_msg_cost")
    got = bench.measure(4, 1)
    assert set(got) == {"rx", "rx_floor", "tx", "tx_floor", "observe"}
    assert all(len(v) == 1 and v[0] > 0 for v in got.values())


def test_the_idle_hub_stand_in_has_everything_a_hub_must() -> None:
    """The benches' hand-written hub (also tests/test_command_batch.py's) satisfies
    :class:`gcs.link_hub.ReceiveHub` (it lacked the receive hold once, and only CI found it)."""
    from gcs.link_hub import ReceiveHub, default_hub

    for hub in (default_hub(), load_bench("gcs_msg_cost")._IdleHub()):
        assert isinstance(hub, ReceiveHub), type(hub)

    class Lacking:  # the check does see a missing method
        def add(self, link: object) -> None: ...

    assert not isinstance(Lacking(), ReceiveHub)
