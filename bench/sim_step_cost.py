"""CPU cost of one simulated second of the simulator's hot path at N vessels (issue 12),
without sockets' scheduling noise: the world + autopilots stepped at ``dt_s`` (100 steps),
and the telemetry the ground station asks for encoded and sent to a local socket (50 ticks:
GLOBAL_POSITION_INT and ATTITUDE at 20 Hz, LOCAL_POSITION_NED at 5 Hz, the default streams).

``--compare DIR`` runs the same measurement on another source tree (e.g. the branch point,
``git archive BASE | tar -x -C DIR``) in alternation with this one (a child process per
measurement, ``--rounds`` rounds, alternating which goes first) and prints every round and
the per-case minimum and median of CPU seconds per simulated second, and their ratio.

Usage: ``python bench/sim_step_cost.py [--sizes 64,240] [--rounds 3] [--compare DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, socket, sys, time
from pathlib import Path
from asv_interface.config import load_config
from vehicle_sim.mavlink_server import SimulatorServer
from pymavlink.dialects.v20 import ardupilotmega as M
path = Path(sys.argv[1])
srv = SimulatorServer(load_config(path), base_port=0, startup_delay_s=0.0)
srv.start(); srv._stop_event.set(); srv._thread.join()
sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); sink.bind(("127.0.0.1", 0))
sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22); sink.setblocking(False)
for i, ep in enumerate(srv._all_endpoints()):
    ep.peer = sink.getsockname()
    for mid, hz in ((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0), (M.MAVLINK_MSG_ID_ATTITUDE, 20.0),
                    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5.0)):
        if mid in ep.streams:
            ep.set_interval(mid, 1e6 / hz, 0.0)
def drain():
    while True:
        try: sink.recv(2048)
        except BlockingIOError: return
for _ in range(20): srv._step()
drain()
fleet, tel = srv.fleet, srv.telemetry
send = getattr(tel, "fast_message", tel.message)  # the scheduler's own (older trees: message)
c0 = time.process_time()
for _ in range(100): fleet.step()
step_s = time.process_time() - c0
now = srv.world.time_s
c0 = time.process_time()
eps = srv._all_endpoints()
for k in range(50):
    t = now + 0.02 * k
    if hasattr(tel, "send_due"):  # the scheduler's own pass (older trees: one by one)
        tel.send_due(eps, t)
    else:
        for ep in eps:
            ep.send_due_telemetry(t, send)
    drain()
tel_s = time.process_time() - c0
srv.stop()
print(json.dumps({"step_s": step_s, "telemetry_s": tel_s}))
"""


def measure(root: Path, n: int, directory: Path) -> dict[str, float]:
    """One child process on the tree at ``root``: CPU s of 1 s of simulation at N vessels."""
    path = directory / f"fleet_{n}.toml"
    if not path.exists():
        sys.path.insert(0, str(_ROOT / "bench"))
        from fleet_scale import config_toml

        path.write_text(config_toml(n))
    env = dict(os.environ, PYTHONPATH=str(root))
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True,
                         text=True, env=env, cwd=root, check=True, timeout=600)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="64,240")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compare", default=None, metavar="DIR")
    a = ap.parse_args(argv)
    trees = [("this tree", _ROOT)] + ([("compare", Path(a.compare))] if a.compare else [])
    print("| N | simulator | round | step CPU s per sim s | telemetry CPU s per sim s | total |")
    print("|---:|---|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory(prefix="sim_step_cost_") as tmp:
        for n in [int(s) for s in a.sizes.split(",") if s.strip()]:
            totals: dict[str, list[float]] = {label: [] for label, _ in trees}
            for k in range(a.rounds):
                for label, root in (trees if k % 2 == 0 else trees[::-1]):
                    r = measure(root, n, Path(tmp))
                    tot = r["step_s"] + r["telemetry_s"]
                    totals[label].append(tot)
                    print(f"| {n} | {label} | {k + 1} | {r['step_s']:.3f} "
                          f"| {r['telemetry_s']:.3f} | {tot:.3f} |", flush=True)
            for label, vals in totals.items():
                print(f"| {n} | {label} | min / median | | | {min(vals):.3f} / "
                      f"{statistics.median(vals):.3f} |")
            if a.compare:
                ratios = [c / t for t, c in zip(totals["this tree"], totals["compare"],
                                                strict=True)]
                print(f"| {n} | compare / this tree (per round) | | | | "
                      f"{', '.join(f'{x:.2f}x' for x in ratios)} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
