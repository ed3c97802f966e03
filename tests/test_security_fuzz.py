"""10,000 random, mutated and out-of-range MAVLink datagrams at the ground station's and the
simulator's ports while a mission runs (issue 10, "Done when" 2): the mission succeeds, no
handler raises (no traceback in the logs, no simulator error), nothing is sent outside
127.0.0.1. Signing is on and the GCS's sockets take datagrams from any address, so every
datagram reaches a parser."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import pytest

from tests.security_support import UdpMission, signed_config, start_attacker

pytestmark = [pytest.mark.slow, pytest.mark.integration]

COUNT = 10_000
SPEEDUP = 2.0


class _Errors(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def test_fuzzed_ports_mission_still_succeeds(tmp_path: Path) -> None:
    cfg = signed_config(tmp_path, signed=True, udp_peer="any")
    m = UdpMission(cfg, speedup=SPEEDUP, relay_vessel="asv2")
    errors = _Errors()
    logging.getLogger("gcs").addHandler(errors)
    gcs_ports = m.gcs_ports()
    spec = {"targets": [p for pair in zip(m.ports.values(), gcs_ports.values(), strict=True)
                        for p in pair],
            "sysids": [*(v.sysid for v in cfg.vessels), cfg.object.tracker_sysid,
                       cfg.gcs.sysid],
            "count": COUNT, "duration_s": 10.0, "seed": 10}
    spec_path = tmp_path / "fuzz.json"
    spec_path.write_text(json.dumps(spec))
    proc = start_attacker("fuzzer.py", spec_path)
    assert proc.stdin is not None
    started: list[float] = []
    dead_threads: list[str] = []

    def on_tick(mission: Any, state: Any, commands: Any) -> None:
        dead_threads.extend(ch.name for ch in m.transport._channels()
                            if not ch.link.receiving and not mission.finished)
        if not started and state.time_s >= 6.0:  # arming done, docking under way
            relay = m.relay
            assert relay is not None
            caps = [f.hex() for f in (relay.to_upstream[:200] + relay.from_upstream[:200])]
            proc.stdin.write(json.dumps({"captures": caps}) + "\n")
            proc.stdin.flush()
            started.append(time.monotonic())

    try:
        summary = m.run(on_tick=on_tick)
        out, err = proc.communicate(timeout=120)
        fuzz_done = time.monotonic()
        sim_counters = m.server.counters
        gcs_stats = m.transport.link_stats()
        sim_errors = list(m.server.errors)
    finally:
        logging.getLogger("gcs").removeHandler(errors)
        if proc.poll() is None:
            proc.kill()
        m.close()
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert out.strip().splitlines()[-1] == f"SENT {COUNT}", out
    kinds = json.loads(out.strip().splitlines()[-2])
    assert all(n > 1000 for n in kinds.values()), kinds
    assert started and fuzz_done - started[0] < 60.0
    assert summary["success"] is True, summary.get("failure")
    assert sim_errors == []
    assert [r.getMessage() for r in errors.records] == []
    assert dead_threads == []  # every receive thread lived through it
    # the datagrams reached the parsers and were dropped there, counted
    assert sum(c["rx_bad"] for c in sim_counters.values()) > 1000
    rejected = sum(s["rejected_unsigned"] + s["rejected_bad_signature"]
                   + s["rejected_replayed"] for s in gcs_stats.values())
    assert rejected > 500, gcs_stats
