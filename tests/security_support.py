"""Shared pieces of the security tests: signed configs, a mission over real UDP, a UDP relay
that captures what crosses it (what an eavesdropper on the radio would record)."""

from __future__ import annotations

import dataclasses
import select
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from asv_interface.config import MissionConfig, load_config
from asv_interface.signing import generate_key, write_key_file
from gcs.mission import Mission
from gcs.runner import run_mission
from gcs.transport_mavlink import MavlinkFleetTransport
from tests.conftest import PAPER_CONFIG, ROOT
from vehicle_sim.mavlink_server import SimulatorServer


def signed_config(tmp_path: Path, *, signed: bool = True, udp_peer: str = "",
                  startup_delay_s: float = 1.0) -> MissionConfig:
    """paper.toml with a signing key file per vessel and for the tracker."""
    cfg = load_config(PAPER_CONFIG)
    vessels = []
    for v in cfg.vessels:
        key_file = ""
        if signed:
            key_file = str(write_key_file(tmp_path / "keys" / f"{v.name}.key", generate_key()))
        vessels.append(dataclasses.replace(v, signing_key_file=key_file, udp_peer=udp_peer))
    tkey = ""
    if signed:
        tkey = str(write_key_file(tmp_path / "keys" / "tracker.key", generate_key()))
    obj = dataclasses.replace(cfg.object, tracker_signing_key_file=tkey,
                              tracker_udp_peer=udp_peer)
    return dataclasses.replace(cfg, vessels=tuple(vessels), object=obj,
                               sim=dataclasses.replace(cfg.sim,
                                                       startup_delay_s=startup_delay_s),
                               bus=dataclasses.replace(cfg.bus, enabled=False))


def start_attacker(script: str, spec_path: Path) -> subprocess.Popen[str]:
    """``tests/<script>`` (spoofer.py, fuzzer.py) on its JSON spec, once it says READY; it
    waits for one line on stdin (its go) and reports on stdout. The caller kills it."""
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / script), str(spec_path)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdin is not None and proc.stdout is not None
    try:
        assert proc.stdout.readline().strip() == "READY"
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    return proc


class SendRecorder:
    """Stands in for a link's ``send``: keeps every message it is given (as sent)."""

    def __init__(self) -> None:
        self.msgs: list[Any] = []

    def send(self, msg: Any) -> bool:
        self.msgs.append(msg)
        return True


class UdpRelay:
    """Forwards datagrams between one client (the GCS) and ``upstream`` (a simulator
    socket), keeping a copy of each: ``to_upstream`` and ``from_upstream``."""

    def __init__(self, upstream: tuple[str, int]) -> None:
        self.upstream = upstream
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.client: tuple[str, int] | None = None
        self.to_upstream: list[bytes] = []
        self.from_upstream: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.front.getsockname()[1])

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                    if len(self.to_upstream) < 20000:
                        self.to_upstream.append(data)
                    self.back.sendto(data, self.upstream)
                elif self.client is not None:
                    if len(self.from_upstream) < 20000:
                        self.from_upstream.append(data)
                    self.front.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.front.close()
        self.back.close()


class UdpMission:
    """The simulator in this process, the GCS transport over UDP, and a way to run the
    mission with something else going on (``during``, called once the links are up)."""

    def __init__(self, cfg: MissionConfig, *, speedup: float = 10.0,
                 relay_vessel: str | None = None) -> None:
        self.cfg = cfg
        self.speedup = speedup
        self.server = SimulatorServer(cfg, speedup=speedup, base_port=0,
                                      host="127.0.0.1").start()
        self.ports = self.server.ports()
        self.relay: UdpRelay | None = None
        conns = {v.name: f"udpout:127.0.0.1:{self.ports[v.name]}" for v in cfg.vessels}
        if relay_vessel is not None:
            self.relay = UdpRelay(("127.0.0.1", self.ports[relay_vessel]))
            conns[relay_vessel] = f"udpout:127.0.0.1:{self.relay.port}"
        self.transport = MavlinkFleetTransport(
            cfg, speedup=speedup, connections=conns,
            tracker_connection=f"udpout:127.0.0.1:{self.ports['tracker']}")
        # every link has sent (so its socket has a port) and heard its peer
        missing = self.transport.wait_for_links(10.0)
        assert not missing, f"links not up: {missing}"

    def gcs_ports(self) -> dict[str, int]:
        """The local UDP port of each GCS link (where its replies arrive)."""
        out = {}
        for name in [*(v.name for v in self.cfg.vessels), "tracker"]:
            port = int(self.transport.link(name)._conn.port.getsockname()[1])
            assert port > 0, name
            out[name] = port
        return out

    def run(self, on_tick: Callable[[Any, Any, Any], None] | None = None) -> dict:
        mission = Mission(self.cfg)
        self.mission = mission
        return run_mission(mission, self.transport, on_tick=on_tick)

    def close(self) -> None:
        self.transport.close()
        self.server.stop()
        if self.relay is not None:
            self.relay.close()
