"""Ground-station CPU per message, in process (issue 12): what one received telemetry
message, one sent MANUAL_CONTROL and one ``observe()`` of a 240-vessel fleet cost the
ground station, next to the raw pymavlink floor measured in the same process.

A :class:`gcs.transport_mavlink.MavlinkFleetTransport` of N vessels (the
``bench/fleet_scale.py`` scenario) is built over UDP on 127.0.0.1 against N sink sockets
(one per vessel, playing the vehicle), with a hub that never starts its thread: this
process drives every link itself, so what is timed is the ground station's own work only.

- ``rx``: per round, every vessel's telemetry of one 50 ms tick (GLOBAL_POSITION_INT +
  ATTITUDE, LOCAL_POSITION_NED every 4th tick, SERVO_OUTPUT_RAW every 5th, HEARTBEAT,
  SYS_STATUS and VFR_HUD every 20th: the simulator's mix), packed untimed by a
  per-vessel pymavlink codec, is sent from the vessel's sink socket and drained by the
  link's ``hub_readable`` (parse, checks, telemetry cache, listeners). Timed: sendto +
  drain. CPU us per message.
- ``rx_floor``: the same datagrams sent the same way, received with ``recvfrom_into`` and
  parsed by a bare pymavlink codec (no checks, no cache): the floor.
- ``tx``: one ``apply`` of a ThrustCommand per vessel (codec, MANUAL_CONTROL encode +
  pack + sendto). CPU us per command; ``tx_floor``: pymavlink ``manual_control_encode`` +
  ``pack`` + sendto.
- ``observe``: ``transport.observe()`` right after one fresh tick of every vessel's
  telemetry (as in the control loop: every position is new), CPU us per call.

Comparing two trees: ``python bench/gcs_msg_cost.py --old /path/to/old/worktree``
runs each tree in its own child process (``PYTHONPATH``), alternating which goes first,
``--rounds`` times, and prints per case the median of each tree's per-round medians, the
new/old ratio per round (min / median / max) and each tree's ratio to the floor.
Without ``--old`` it measures this tree only.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[1]


class _IdleHub:
    """A LinkHub stand-in that never runs a thread: the bench drives the links itself."""

    def add(self, link: Any) -> None:
        pass

    def remove(self, link: Any) -> None:
        pass

    def serving(self, link: Any) -> bool:
        return True

    def hold_receive(self, max_s: float = 0.0) -> None:  # no receive loop to hold
        pass

    def release_receive(self) -> None:
        pass


def _telemetry_frames(mav: Any, k: int, i: int) -> list[bytes]:
    """One vessel's datagrams of tick ``k`` (packed by its own codec ``mav``)."""
    t_ms = 1000 + 50 * k
    lat = 389786000 + 100 * i + (k % 7)
    lon = -764800000 + 100 * i - (k % 5)
    out = [mav.global_position_int_encode(t_ms, lat, lon, 0, 0, 10, -5, 0, 9000).pack(mav),
           mav.attitude_encode(t_ms, 0.01, -0.02, 1.0 + 0.001 * k, 0.0, 0.0, 0.05).pack(mav)]
    if k % 4 == 0:
        out.append(mav.local_position_ned_encode(t_ms, 1.0 * i, 2.0, 0.0, 0.1, 0.2, 0.0)
                   .pack(mav))
    if k % 20 == 0:
        out.append(mav.heartbeat_encode(10, 3, 129, 15, 4).pack(mav))
    # the simulator's other streams at their rates (an ArduPilot boat's: SERVO_OUTPUT_RAW
    # ~4 Hz, SYS_STATUS and VFR_HUD ~1 Hz; 15 % of the messages at 64 vessels)
    if k % 5 == 0:
        out.append(mav.servo_output_raw_encode(1000 * t_ms, 0, 1500, 1500, 1100, 1500, 1500,
                                               1500, 1500, 1500).pack(mav))
    if k % 20 == 5:
        out.append(mav.sys_status_encode(0x2020FF, 0x2020FF, 0x2020FF, 150, 12600, 250, 80,
                                         0, 0, 0, 0, 0, 0).pack(mav))
    if k % 20 == 10:
        out.append(mav.vfr_hud_encode(0.0, 0.3, 90, 20, 0.0, 0.0).pack(mav))
    return out


def _build(n: int, directory: Path) -> tuple[Any, list[socket.socket], list[Any]]:
    sys.path.insert(0, str(_ROOT / "bench"))
    import fleet_scale
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from gcs.transport_mavlink import MavlinkFleetTransport

    _, cfg = fleet_scale.load_scenario(n, directory)
    sinks = []
    for _ in range(n + 1):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        sinks.append(s)
    conns = {v.name: f"udpout:127.0.0.1:{sinks[i].getsockname()[1]}"
             for i, v in enumerate(cfg.vessels)}
    tr = MavlinkFleetTransport(cfg, connections=conns, hub=_IdleHub(),
                               close_timeout_s=0.05, tracker_connection=f"udpout:127.0.0.1:"
                                                  f"{sinks[n].getsockname()[1]}")
    codecs = [mavlink2.MAVLink(None, srcSystem=v.sysid, srcComponent=1) for v in cfg.vessels]
    for i, ch in enumerate(tr.vessels):  # each vessel's EKF origin first
        ch.link.telemetry.update(codecs[i].gps_global_origin_encode(389786000, -764800000, 0),
                                 time.monotonic())
    return tr, sinks, codecs


def pin_tree() -> str:
    """In a child timing the tree on ``PYTHONPATH``: that tree first on ``sys.path`` and
    this file's tree already on it (at the end), so that importing ``fleet_scale`` (which
    puts its own tree first unless it is there, and imports ``controllers``) leaves the
    timed tree first; returns the tree ``gcs``, ``controllers`` and ``asv_interface`` were
    all loaded from (the caller checks it)."""
    tree = os.environ.get("PYTHONPATH", "").split(os.pathsep)[0]
    if tree:
        sys.path.insert(0, tree)
    sys.path.append(str(_ROOT))
    sys.path.insert(0, str(_ROOT / "bench"))
    import fleet_scale  # noqa: F401

    import asv_interface
    import controllers
    import gcs

    trees = {str(Path(m.__file__).resolve().parents[1])
             for m in (gcs, controllers, asv_interface) if m.__file__ is not None}
    if len(trees) != 1:
        raise RuntimeError(f"packages loaded from several trees: {sorted(trees)}")
    return trees.pop()


def _drain(sock: socket.socket) -> None:
    while True:
        try:
            sock.recv(512)
        except OSError:
            return


class _Rig:
    """The transport, the vessels' sockets and codecs, and the floor's bare codecs."""

    def __init__(self, tr: Any, sinks: list[socket.socket], codecs: list[Any]) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self.tr, self.sinks, self.codecs, self.n = tr, sinks, codecs, len(codecs)
        self.links = [ch.link for ch in tr.vessels]
        self.addrs = [ln._conn.port.getsockname() for ln in self.links]
        self.floor_rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.floor_tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.floor_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.floor_sock.bind(("127.0.0.1", 0))
        self.floor_sock.setblocking(False)
        self.floor_addr = self.floor_sock.getsockname()
        self.buf = bytearray(65535)
        self.view = memoryview(self.buf)
        self.k = 0

    def next_frames(self) -> list[list[bytes]]:
        frames = [_telemetry_frames(self.codecs[i], self.k, i) for i in range(self.n)]
        self.k += 1
        return frames

    def deliver(self, frames: list[list[bytes]]) -> None:
        for i in range(self.n):
            s, a = self.sinks[i], self.addrs[i]
            for f in frames[i]:
                s.sendto(f, a)
            self.links[i].hub_readable()

    def floor_parse(self, frames: list[list[bytes]]) -> None:
        sock, buf, view = self.floor_sock, self.buf, self.view
        for i in range(self.n):
            s = self.sinks[i]
            for f in frames[i]:
                s.sendto(f, self.floor_addr)
            while True:
                try:
                    m = sock.recvfrom_into(buf)[0]
                except OSError:
                    break
                self.floor_rx.parse_buffer(view[:m])

    def rx_round(self) -> tuple[float, float]:
        rx_cpu = floor_cpu = 0.0
        count = 0
        for _tick in range(8):
            frames = self.next_frames()
            c0 = time.thread_time()
            self.deliver(frames)
            rx_cpu += time.thread_time() - c0
            count += sum(len(f) for f in frames)
            c0 = time.thread_time()
            self.floor_parse(frames)
            floor_cpu += time.thread_time() - c0
        return 1e6 * rx_cpu / count, 1e6 * floor_cpu / count

    def tx_round(self) -> tuple[float, float]:
        from gcs.vessel import ThrustCommand

        n, ftx = self.n, self.floor_tx
        cmds = [(i, ThrustCommand(37.0 * ((i % 9) - 4))) for i in range(n)]
        tx_cpu = floor_cpu = 0.0
        for _tick in range(8):
            c0 = time.thread_time()
            self.tr.apply(cmds)
            tx_cpu += time.thread_time() - c0
            c0 = time.thread_time()
            for i in range(n):
                self.floor_sock.sendto(ftx.manual_control_encode(
                    i + 1, 0, 0, (i % 9) * 100 - 400, 0, 0).pack(ftx), self.addrs[i])
            floor_cpu += time.thread_time() - c0
            for s in self.sinks:
                _drain(s)
            for ln in self.links:  # the floor's datagrams landed on the links' sockets
                _drain(ln._conn.port)
        return 1e6 * tx_cpu / (8 * n), 1e6 * floor_cpu / (8 * n)

    def observe_round(self) -> float:
        obs = []
        for _ in range(6):  # each after one fresh tick of telemetry (untimed)
            self.deliver(self.next_frames())
            c0 = time.thread_time()
            self.tr.observe()
            obs.append(time.thread_time() - c0)
        return 1e6 * statistics.median(obs)


def measure(n: int, rounds: int) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"rx": [], "rx_floor": [], "tx": [], "tx_floor": [],
                                   "observe": []}
    with tempfile.TemporaryDirectory() as tmp:
        tr, sinks, codecs = _build(n, Path(tmp))
        rig = _Rig(tr, sinks, codecs)
        try:
            for _ in range(rounds):
                rx, rx_floor = rig.rx_round()
                tx, tx_floor = rig.tx_round()
                out["rx"].append(rx)
                out["rx_floor"].append(rx_floor)
                out["tx"].append(tx)
                out["tx_floor"].append(tx_floor)
                out["observe"].append(rig.observe_round())
        finally:
            tr.close()
            rig.floor_sock.close()
            for s in sinks:
                s.close()
    return out


def _child(tree: str, n: int, rounds: int) -> dict[str, list[float]]:
    env = dict(os.environ, PYTHONPATH=tree)
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child",
                        "--n", str(n), "--rounds", str(rounds)],
                       env=env, capture_output=True, text=True, check=True, cwd=tree)
    got = json.loads(r.stdout.strip().splitlines()[-1])
    loaded = got.pop("tree")
    if Path(loaded) != Path(tree).resolve():
        raise RuntimeError(f"the child timed {loaded}, not {tree}")
    return got


CASES = (("rx", "rx_floor", "us per received message"),
         ("tx", "tx_floor", "us per sent MANUAL_CONTROL"),
         ("observe", None, "us per observe()"))


def compare(old: str, n: int, rounds: int, inner: int) -> str:
    res: dict[str, dict[str, list[float]]] = {"old": {}, "new": {}}
    new = str(_ROOT)
    for r in range(rounds):
        order = [("old", old), ("new", new)] if r % 2 == 0 else [("new", new), ("old", old)]
        for label, tree in order:
            got = _child(tree, n, inner)
            for key, vals in got.items():
                res[label].setdefault(key, []).append(statistics.median(vals))
    lines = [f"N = {n}, {rounds} rounds (alternating order) x {inner} inner, CPU time of "
             f"the timing thread; load {os.getloadavg()[0]:.1f}",
             "| case | old | new | new/old (min / median / max) | old / floor | new / floor |",
             "|---|---|---|---|---|---|"]
    for key, floor_key, what in CASES:
        o, w = res["old"][key], res["new"][key]
        ratios = sorted(b / a for a, b in zip(o, w, strict=True))
        of = nf = "-"
        if floor_key is not None:
            fl_o = statistics.median(res["old"][floor_key])
            fl_n = statistics.median(res["new"][floor_key])
            of = f"{statistics.median(o) / fl_o:.2f}x (floor {fl_o:.1f})"
            nf = f"{statistics.median(w) / fl_n:.2f}x (floor {fl_n:.1f})"
        lines.append(f"| {what} | {statistics.median(o):.1f} | {statistics.median(w):.1f} | "
                     f"{ratios[0]:.2f} / {statistics.median(ratios):.2f} / {ratios[-1]:.2f} "
                     f"| {of} | {nf} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=240)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--inner", type=int, default=3)
    ap.add_argument("--old", default="", help="another tree to compare against")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    logging.disable(logging.WARNING)  # the closing HOLDs time out: nobody answers
    if a.child:
        tree = pin_tree()
        print(json.dumps({"tree": tree, **measure(a.n, a.rounds)}))
        return 0
    if a.old:
        print(compare(a.old, a.n, a.rounds, a.inner))
        return 0
    sys.path.insert(0, str(_ROOT))
    got = measure(a.n, a.inner)
    for key, floor_key, what in CASES:
        v = statistics.median(got[key])
        tail = f" ({v / statistics.median(got[floor_key]):.2f}x floor)" if floor_key else ""
        print(f"{what}: {v:.1f}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
