"""Simulator throughput (issue 12): does ``python -m vehicle_sim`` keep every requested
telemetry rate with N vessels?

A light ground station in this process (no pymavlink on the receive path: one non-blocking
UDP socket per endpoint, datagrams counted by the MAVLink 2 message id in their header)
says HEARTBEAT to every vessel and the tracker at 1 Hz and asks, as
:class:`gcs.transport_mavlink.MavlinkFleetTransport` does, for GLOBAL_POSITION_INT and
ATTITUDE at ``--hz`` (20) and LOCAL_POSITION_NED at a quarter of it (vessels),
GLOBAL_POSITION_INT and ATTITUDE at ``--hz`` (tracker), by MAV_CMD_SET_MESSAGE_INTERVAL,
re-sent every second while the streams settle (``settle_s``). Then it counts ``--seconds``
of wall time. Printed per N:

* delivered / requested of the requested streams per **wall** second (what a GCS sees) and
  per **sim** second (the simulator's own clock, from the tracker's time_boot_ms);
* sim seconds per wall second (1.0 = on time at ``--speedup 1``);
* the simulator's CPU (its process and children, from /proc): cores = CPU s / wall s,
  CPU s per sim s (below 1: one core can keep up; the load-independent number) and CPU us
  per message received here;
* the simulator's own count (``STATS`` line on its stderr at exit: delivered / requested
  over its whole run, in sim and in wall time).

``--profile FILE``: run the simulator in this process instead (a thread under cProfile;
the client runs in a forked child), and write the pstats to FILE.

``--sim-workers K[,K2...]``: run the simulator with ``--workers K`` (default 1: one
process); several values are run interleaved per round like trees. With workers the CPU
is the owner's plus every worker's (each process's own user + system time), and the row
also shows each process's CPU s per sim s (owner + workers).

``--compare DIR``: also run the simulator of another source tree (e.g. the branch point,
``git archive BASE | tar -x -C DIR``), interleaved with this one for ``--rounds`` rounds
(alternating which goes first).

Usage: ``python bench/sim_rates.py [--sizes 64,240] [--seconds 10]
[--compare DIR --rounds 3]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

M = mavlink2
GPI, ATT, LPN = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def _msgid(buf: bytes) -> int:
    if len(buf) < 10 or buf[0] != 0xFD:
        return -1
    return buf[7] | (buf[8] << 8) | (buf[9] << 16)


class LightGcs:
    """One UDP socket per endpoint, counting what arrives by message id."""

    def __init__(self, host: str, ports: list[int], sysids: list[int], hz: float) -> None:
        self.socks = []
        self.encs = []
        self.wanted: list[dict[int, float]] = []
        for k, port in enumerate(ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind((host, 0))
            s.connect((host, port))
            s.setblocking(False)
            self.socks.append(s)
            self.encs.append(M.MAVLink(None, srcSystem=255, srcComponent=190))
            tracker = k == len(ports) - 1
            self.wanted.append({GPI: hz, ATT: hz} if tracker else
                               {GPI: hz, ATT: hz, LPN: hz / 4})
        self.sysids = sysids
        self.counts = [dict.fromkeys((GPI, ATT, LPN), 0) for _ in ports]
        self.tracker_ms = 0

    def requested_per_s(self) -> float:
        return sum(sum(w.values()) for w in self.wanted)

    def heartbeats(self) -> None:
        for s, enc in zip(self.socks, self.encs, strict=True):
            s.send(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc))

    def request(self) -> None:
        for k, (s, enc) in enumerate(zip(self.socks, self.encs, strict=True)):
            for mid in self.wanted[k]:
                msg = enc.command_long_encode(self.sysids[k], 1, 511, 0, mid,
                                              1e6 / self.wanted[k][mid], 0, 0, 0, 0, 0)
                s.send(msg.pack(enc))

    def poll(self) -> None:
        last = len(self.socks) - 1
        for k, s in enumerate(self.socks):
            c = self.counts[k]
            while True:
                try:
                    buf = s.recv(512)
                except (BlockingIOError, InterruptedError):
                    break
                mid = _msgid(buf)
                if mid in c:
                    c[mid] += 1
                    if k == last and mid == GPI:
                        self.tracker_ms = struct.unpack_from("<I", buf, 10)[0]

    def total(self) -> int:
        return sum(sum(c.values()) for c in self.counts)

    def close(self) -> None:
        for s in self.socks:
            s.close()


def run_client(host: str, ports: list[int], sysids: list[int], hz: float, seconds: float,
               settle_s: float = 3.0, cpu: Any = None) -> dict[str, Any]:
    """Request the streams, let them settle, count ``seconds`` of wall time (``cpu()``: the
    simulator's CPU seconds so far, if known)."""
    gcs = LightGcs(host, ports, sysids, hz)
    try:
        t0 = time.monotonic()
        next_hb = next_req = t0
        start = None
        base = ms0 = 0
        cpu0 = math.nan
        while True:
            now = time.monotonic()
            if now >= next_hb:
                gcs.heartbeats()
                next_hb += 1.0
            if start is None and now >= next_req:
                gcs.request()
                next_req += 1.0
            gcs.poll()
            if start is None and now - t0 >= settle_s:
                start, base, ms0 = now, gcs.total(), gcs.tracker_ms
                cpu0 = cpu() if cpu is not None else math.nan
            if start is not None and now - start >= seconds:
                break
            time.sleep(0.002)
        wall = time.monotonic() - start
        sim_cpu = (cpu() if cpu is not None else math.nan) - cpu0
        got = gcs.total() - base
        sim = (gcs.tracker_ms - ms0) / 1000.0
        req = gcs.requested_per_s()
        return {"wall_s": wall, "sim_s": sim, "received": got,
                "delivered_wall": got / (req * wall),
                "delivered_sim": got / (req * sim) if sim > 0 else 0.0,
                "sim_per_wall": sim / wall, "sim_cores": sim_cpu / wall,
                "cpu_per_sim_s": sim_cpu / sim if sim > 0 else math.nan,
                "cpu_us_per_msg": 1e6 * sim_cpu / max(1, got)}
    finally:
        gcs.close()


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12]) + int(fields[13]) + int(fields[14])) / tick


def _own_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` itself (not its children)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _config(n: int, directory: Path) -> Path:
    from bench.fleet_scale import config_toml

    path = directory / f"fleet_{n}.toml"
    path.write_text(config_toml(n))
    return path


def run_child(n: int, seconds: float, hz: float, directory: Path,
              sim_root: Path = _ROOT, workers: int = 1) -> dict:
    """``python -m vehicle_sim`` (of the tree at ``sim_root``; ``--workers`` if not 1) as a
    child, the light GCS here."""
    path = _config(n, directory)
    cmd = [sys.executable, "-m", "vehicle_sim", "--config", str(path), "--base-port", "0",
           "--host", "127.0.0.1", "--startup-delay", "0"]
    if workers != 1:
        cmd += ["--workers", str(workers)]
    env = dict(os.environ, PYTHONPATH=str(sim_root))
    err = open(directory / f"sim_{n}.err", "w+")  # noqa: SIM115
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, env=env,
                            cwd=sim_root)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if not line.startswith("READY "):
            raise RuntimeError(f"simulator did not start: {line!r}")
        ready = json.loads(line[6:])
        ports = [ready["vessels"][f"asv{i + 1}"] for i in range(n)] + [ready["tracker"]]
        sysids = list(range(1, n + 1)) + [254]
        pids = [proc.pid] + [int(p) for p in ready.get("workers", [])]
        per_process: list[list[float]] = []

        def cpu() -> float:  # every process's own time (workers are not reaped while running)
            per_process.append([_own_cpu_s(p) for p in pids])
            return sum(per_process[-1]) if len(pids) > 1 else _cpu_s(proc.pid)
        out = run_client("127.0.0.1", ports, sysids, hz, seconds, cpu=cpu)
        if len(per_process) >= 2 and out["sim_s"] > 0:
            out["cpu_per_sim_s_each"] = [(b - a) / out["sim_s"] for a, b in
                                         zip(per_process[0], per_process[-1], strict=True)]
    finally:
        proc.terminate()
        proc.wait(10)
        err.seek(0)
        stats = [ln for ln in err.read().splitlines() if ln.startswith("STATS ")]
        err.close()
    out["sim_stats"] = json.loads(stats[-1][6:]) if stats else None
    out["n"] = n
    out["workers"] = workers
    return out


def run_profiled(n: int, seconds: float, hz: float, directory: Path, pstats_path: str) -> dict:
    """The simulator in a thread of this process under cProfile; the client forked."""
    import cProfile
    import multiprocessing

    from asv_interface.config import load_config
    from vehicle_sim.mavlink_server import SimulatorServer

    cfg = load_config(_config(n, directory))
    srv = SimulatorServer(cfg, base_port=0, host="127.0.0.1", startup_delay_s=0.0)
    prof = cProfile.Profile()
    run = srv._run

    def profiled_run() -> None:
        prof.enable()
        try:
            run()
        finally:
            prof.disable()

    srv._run = profiled_run  # type: ignore[method-assign]
    srv.start()
    ports = srv.ports()
    plist = [ports[f"asv{i + 1}"] for i in range(n)] + [ports["tracker"]]
    ctx = multiprocessing.get_context("fork")
    rx, tx = ctx.Pipe(duplex=False)

    def child() -> None:
        tx.send(run_client("127.0.0.1", plist, list(range(1, n + 1)) + [254], hz, seconds))

    p = ctx.Process(target=child)
    p.start()
    out = rx.recv()
    p.join()
    srv.stop()
    prof.dump_stats(pstats_path)
    out["n"] = n
    return out


def _row(label: str, r: dict) -> str:
    own = r.get("sim_stats") or {}
    own_s = (f"{100 * own['delivered_of_requested_sim']:.1f} % sim, "
             f"{100 * own['delivered_of_requested_wall']:.1f} % wall"
             if own.get("requested_wall") else "-")
    each = r.get("cpu_per_sim_s_each")
    each_s = " + ".join(f"{c:.2f}" for c in each) if each else "-"
    return (f"| {r['n']} | {label} | {r.get('workers', 1)} "
            f"| {100 * r['delivered_wall']:.1f} % "
            f"| {100 * r['delivered_sim']:.1f} % | {r['sim_per_wall']:.2f} "
            f"| {r['sim_cores']:.2f} | {r['cpu_per_sim_s']:.2f} | {r['cpu_us_per_msg']:.0f} "
            f"| {each_s} | {own_s} |")


HEADER = ("| N | simulator | workers | delivered/requested (wall) | (sim) | sim s per wall s "
          "| sim CPU (cores) | sim CPU s per sim s | sim CPU us per msg "
          "| per process (owner + workers) CPU s per sim s | sim's own count |\n"
          "|---:|---|---:|---:|---:|---:|---:|---:|---:|---|---:|")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="64,240")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--hz", type=float, default=20.0)
    ap.add_argument("--profile", default=None, metavar="FILE")
    ap.add_argument("--compare", default=None, metavar="DIR",
                    help="another source tree's simulator, run interleaved with this one")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--sim-workers", default="1", metavar="K[,K2...]",
                    help="the simulator's --workers (several: interleaved per round)")
    a = ap.parse_args(argv)
    workers = [int(s) for s in a.sim_workers.split(",") if s.strip()]
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    print(HEADER, flush=True)
    with tempfile.TemporaryDirectory(prefix="sim_rates_") as tmp:
        for n in sizes:
            if a.profile:
                r = run_profiled(n, a.seconds, a.hz, Path(tmp), a.profile)
                r.update(sim_cores=math.nan, cpu_per_sim_s=math.nan, cpu_us_per_msg=math.nan)
                print(_row("this tree (profiled)", r), flush=True)
                continue
            trees = [("this tree", _ROOT, w) for w in workers] + (
                [("compare", Path(a.compare), 1)] if a.compare else [])
            for k in range(a.rounds):
                for label, root, w in (trees if k % 2 == 0 else trees[::-1]):
                    r = run_child(n, a.seconds, a.hz, Path(tmp), root, workers=w)
                    print(_row(f"{label} (round {k + 1})", r), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
