"""One manipulation tick of the ground station at N vessels, in process (issue 12): what
``observe``, the geometry monitor, the allocation (eq. 7 + the ``paper`` allocator) and the
N MANUAL_CONTROL sends of one 50 ms tick cost, and what the receive side costs per tick.

The ``bench/fleet_scale.py`` scenario (the barge, N boats on two rings) over real UDP
sockets on 127.0.0.1, as in ``bench/gcs_msg_cost.py``: a
:class:`gcs.transport_mavlink.MavlinkFleetTransport` whose hub never starts its thread,
one sink socket per vessel playing the vehicle (its telemetry packed untimed by its own
pymavlink codec: GLOBAL_POSITION_INT + ATTITUDE at the vessel's start pose every tick,
LOCAL_POSITION_NED every 4th, HEARTBEAT every 20th; the tracker's GLOBAL_POSITION_INT +
ATTITUDE of the barge at the origin). The mission is ``fleet_scale``'s, put into its
manipulation phase with the initial phantoms as its attachment poses; the tick is
``fleet_scale``'s manipulate tick: ``observe`` -> ``_observe_geometry`` -> ``_allocate``
-> one ThrustCommand per vessel -> ``apply``.

Per tick, CPU time (``time.thread_time``) of the one thread doing the work:

- ``apply_velocity``: one ``apply`` of N VelocityCommands (the engagement's
  SET_POSITION_TARGET_LOCAL_NED), after the tick, not part of it;
- ``rx``: delivering one tick of every vessel's and the tracker's telemetry (sendto from
  the sinks + each link's ``hub_readable``: parse, checks, cache, listeners);
- ``observe``, ``geometry``, ``allocate`` (including building the commands), ``apply``;
  ``tick`` = the four together.

Comparing two trees: ``python bench/manip_tick_cost.py --old /path/to/old/worktree
[--n 64,240]`` keeps one child process per tree (``PYTHONPATH``) with its rig built, and
asks each in turn for ``--ticks`` ticks, alternating which goes first, ``--rounds`` times
(fine-grained interleaving: the machine is shared, its load changes within seconds); per
case the median of each tree's per-round medians and the new/old ratio per round (min /
median / max). Without ``--old``: this tree only.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
CASES = ("rx", "observe", "geometry", "allocate", "apply", "tick", "apply_velocity")


def _vessel_frames(mav: Any, k: int, lat: int, lon: int, yaw: float) -> list[bytes]:
    t_ms = 1000 + 50 * k
    hdg = int(round((yaw % 6.283185307179586) * 18000 / 3.141592653589793)) % 36000
    out = [mav.global_position_int_encode(t_ms, lat + (k % 3), lon - (k % 2), 0, 0, 1, -1, 0,
                                          hdg).pack(mav),
           mav.attitude_encode(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.001).pack(mav)]
    if k % 4 == 0:
        out.append(mav.local_position_ned_encode(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))
    if k % 20 == 0:
        out.append(mav.heartbeat_encode(10, 3, 129, 0, 4).pack(mav))
    return out


class _TickRig:
    """The transport, the vessels' sockets and codecs, the mission in manipulation."""

    def __init__(self, n: int, directory: Path) -> None:
        sys.path.insert(0, str(_ROOT / "bench"))
        import fleet_scale
        import gcs_msg_cost
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        from asv_interface.frames import degrees_to_e7, yaw_ned_from_theta_enu

        tr, sinks, codecs = gcs_msg_cost._build(n, directory)
        self.tr, self.sinks, self.codecs, self.n = tr, sinks, codecs, n
        self.links = [ch.link for ch in tr.vessels] + [tr.tracker.link]
        self.addrs = [ln._conn.port.getsockname() for ln in self.links]
        self.codecs.append(mavlink2.MAVLink(None, srcSystem=tr.cfg.object.tracker_sysid,
                                            srcComponent=1))
        origin = tr.world_origin
        self.fix: list[tuple[int, int, float]] = []
        poses = [v.start_pose_world for v in tr.cfg.vessels] + [(0.0, 0.0, 0.0)]
        for x, y, th in poses:
            lat, lon, _ = origin.geodetic_from_enu([float(x), float(y), 0.0])
            self.fix.append((degrees_to_e7(lat), degrees_to_e7(lon),
                             yaw_ned_from_theta_enu(float(th))))
        self.k = 0
        cfg = tr.cfg
        self.mission = fleet_scale._engaging_mission(cfg, None, {})
        self.mission.planner = None
        self.mission.phase = "manipulate"
        self.tick = fleet_scale._manipulate_tick(self.mission, n)
        self.deliver()

    def next_frames(self) -> list[list[bytes]]:
        k = self.k
        self.k += 1
        return [_vessel_frames(self.codecs[i], k, *self.fix[i]) for i in range(self.n + 1)]

    def deliver(self, frames: list[list[bytes]] | None = None) -> None:
        for i, fr in enumerate(self.next_frames() if frames is None else frames):
            s, a = self.sinks[i], self.addrs[i]
            for f in fr:
                s.sendto(f, a)
            self.links[i].hub_readable()

    def one_tick(self) -> dict[str, float]:
        from gcs.vessel import ThrustCommand

        tt = time.thread_time
        out: dict[str, float] = {}
        frames = self.next_frames()  # packed untimed: the vehicles' work
        c0 = tt()
        self.deliver(frames)
        c1 = tt()
        out["rx"] = c1 - c0
        state = self.tr.observe()
        c2 = tt()
        obj = state.object
        assert obj is not None, "the tracker's pose did not arrive"
        self.mission._observe_geometry(state, obj)
        c3 = tt()
        thrust, _ = self.mission._allocate(obj, state.time_s)
        cmds = [(i, ThrustCommand(float(thrust[i]))) for i in range(self.n)]
        c4 = tt()
        self.tr.apply(cmds)
        c5 = tt()
        out.update(observe=c2 - c1, geometry=c3 - c2, allocate=c4 - c3, apply=c5 - c4,
                   tick=c5 - c1)
        out["apply_velocity"] = self.apply_velocity()
        for s in self.sinks:
            _drain(s)
        return out

    def apply_velocity(self) -> float:
        """CPU s of one ``apply`` of an engagement tick's N VelocityCommands
        (SET_POSITION_TARGET_LOCAL_NED): speeds 0.5, 0.75, 1.0 and 1.25 x the vessel's max
        speed (capped), in all directions; not part of ``tick``."""
        from gcs.vessel import VelocityCommand

        cmds = []
        for i, v in enumerate(self.tr.cfg.vessels):
            speed, a = v.max_speed_mps * (0.5 + 0.25 * (i % 4)), 0.7 * i + 0.01 * self.k
            cmds.append((i, VelocityCommand(np.array([speed * np.cos(a), speed * np.sin(a)]))))
        c0 = time.thread_time()
        self.tr.apply(cmds)
        return time.thread_time() - c0

    def close(self) -> None:
        self.tr.close()
        for s in self.sinks:
            s.close()


def _drain(sock: Any) -> None:
    while True:
        try:
            sock.recv(512)
        except OSError:
            return


def measure(n: int, ticks: int) -> dict[str, list[float]]:
    """Per case, CPU us of each of ``ticks`` ticks (after 3 untimed warm-up ticks)."""
    out: dict[str, list[float]] = {c: [] for c in CASES}
    with tempfile.TemporaryDirectory() as tmp:
        rig = _TickRig(n, Path(tmp))
        try:
            for _ in range(3):
                rig.one_tick()
            for _ in range(ticks):
                for key, v in rig.one_tick().items():
                    out[key].append(1e6 * v)
        finally:
            rig.close()
    return out


def serve(n: int) -> None:
    """Child side of :func:`compare`: build the rig, then per line ``k`` on stdin run
    ``k`` ticks and print their per-case CPU us (one JSON line); an empty line ends."""
    sys.path.insert(0, str(_ROOT / "bench"))
    import gcs_msg_cost

    tree = gcs_msg_cost.pin_tree()
    with tempfile.TemporaryDirectory() as tmp:
        rig = _TickRig(n, Path(tmp))
        try:
            for _ in range(3):
                rig.one_tick()
            print(f"ready {tree}", flush=True)
            for line in sys.stdin:
                if not line.strip():
                    break
                got: dict[str, list[float]] = {c: [] for c in CASES}
                for _ in range(int(line)):
                    for key, v in rig.one_tick().items():
                        got[key].append(1e6 * v)
                print(json.dumps(got), flush=True)
        finally:
            rig.close()


def _start(tree: str, n: int) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=tree)
    p = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--child",
                          "--n", str(n)], env=env, cwd=tree, text=True,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert p.stdout is not None
    line = p.stdout.readline().split(maxsplit=1)
    if line != ["ready", str(Path(tree).resolve()) + "\n"] and line != [
            "ready", str(Path(tree).resolve())]:
        p.kill()
        raise RuntimeError(f"the child for {tree} said {line}")
    return p


def _ask(p: subprocess.Popen[str], ticks: int) -> dict[str, list[float]]:
    assert p.stdin is not None and p.stdout is not None
    p.stdin.write(f"{ticks}\n")
    p.stdin.flush()
    return json.loads(p.stdout.readline())


def compare(old: str, n: int, rounds: int, ticks: int) -> str:
    """Both trees' rigs live at once (one child process each); per round each runs
    ``ticks`` ticks, alternating which goes first: the two are timed seconds apart at most,
    so a change of the machine's load falls on both."""
    procs = {"old": _start(old, n), "new": _start(str(_ROOT), n)}
    res: dict[str, dict[str, list[float]]] = {"old": {}, "new": {}}
    try:
        for r in range(rounds):
            for label in (("old", "new") if r % 2 == 0 else ("new", "old")):
                for key, vals in _ask(procs[label], ticks).items():
                    res[label].setdefault(key, []).append(statistics.median(vals))
    finally:
        for p in procs.values():
            assert p.stdin is not None
            p.stdin.write("\n")
            p.stdin.close()
            p.wait(30)
    lines = [f"N = {n}, {rounds} rounds (alternating order) x {ticks} ticks, median CPU us "
             f"per tick of the timing thread; load {os.getloadavg()[0]:.1f}",
             "| case | old | new | new/old (min / median / max) |", "|---|---|---|---|"]
    for key in CASES:
        o, w = res["old"][key], res["new"][key]
        ratios = sorted(b / a for a, b in zip(o, w, strict=True))
        lines.append(f"| {key} | {statistics.median(o):.0f} | {statistics.median(w):.0f} | "
                     f"{ratios[0]:.2f} / {statistics.median(ratios):.2f} / {ratios[-1]:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="240", help="fleet sizes, comma separated")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--ticks", type=int, default=5)
    ap.add_argument("--old", default="", help="another tree to compare against")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    logging.disable(logging.WARNING)  # the closing HOLDs time out: nobody answers
    sizes = [int(s) for s in a.n.split(",")]
    if a.child:
        serve(sizes[0])
        return 0
    for n in sizes:
        if a.old:
            print(compare(a.old, n, a.rounds, a.ticks))
            continue
        sys.path.insert(0, str(_ROOT))
        got = measure(n, a.ticks)
        print(f"N = {n}: " + ", ".join(f"{k} {statistics.median(got[k]):.0f} us"
                                       for k in CASES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
