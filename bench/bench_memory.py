"""Ground-station memory over a 1 h mission: flat once the in-memory history is full.

The paper's scenario (``configs/paper.toml``, ArduPilot boats) with ``max_duration_s`` and
``settle_hold_s`` stretched so that the mission docks, moves the object and then holds it
at the target for the rest of the hour (every tick of the hold is a manipulation tick:
PD + allocator + thrust for every boat, logged and recorded). It runs in process (the
simulated world stepped as fast as the CPU allows) with the run's full recorder (MCAP with
the figures' data and the Foxglove channels, into a temporary directory), as ``gcs
simulate`` runs it. Every 5 simulated minutes it prints the process RSS, tracemalloc's
current traced memory, and the size of the mission's own structures (its log and events,
pickled); at the end, the slope of each against mission time over the samples after
``--warmup-s`` (the history fills up in the first minutes)::

    python bench/bench_memory.py [--duration-s 3600] [--every-s 300] [--warmup-s 600]
                                 [--no-tracemalloc]
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from asv_interface.config import MissionConfig, load_config  # noqa: E402
from gcs.mission import Mission  # noqa: E402
from gcs.recorder import McapRecorder  # noqa: E402
from gcs.run_outputs import RunRecorder  # noqa: E402
from gcs.runner import run_mission  # noqa: E402
from gcs.transport_inproc import InProcessTransport  # noqa: E402


def long_mission_config(duration_s: float, config: Path | None = None) -> MissionConfig:
    """The paper's mission, held at the target for 95 % of ``duration_s`` (it settles in
    about a minute, so it ends ``done`` near ``duration_s`` of mission time)."""
    cfg = load_config(config or _ROOT / "configs" / "paper.toml")
    mission = dataclasses.replace(cfg.mission, max_duration_s=float(duration_s),
                                  settle_hold_s=0.95 * float(duration_s))
    return dataclasses.replace(cfg, mission=mission)


def rss_kib() -> int:
    """Resident set size of this process (Linux /proc), KiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def structures_bytes(mission: Mission) -> int:
    """The mission's per-tick structures (its log and events), pickled."""
    return len(pickle.dumps((mission.log, list(mission.events)), protocol=5))


def slope(ts: list[float], ys: list[float]) -> float:
    """Least-squares slope dy/dt (0 with fewer than two points)."""
    if len(ts) < 2:
        return 0.0
    return float(np.polyfit(np.asarray(ts, float), np.asarray(ys, float), 1)[0])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration-s", type=float, default=3600.0, help="mission time")
    p.add_argument("--every-s", type=float, default=300.0, help="sample every (mission s)")
    p.add_argument("--warmup-s", type=float, default=600.0,
                   help="slopes from samples after this mission time")
    p.add_argument("--no-tracemalloc", action="store_true", help="RSS only (faster)")
    p.add_argument("--config", type=Path, default=None)
    args = p.parse_args(argv)

    cfg = long_mission_config(args.duration_s, args.config)
    if not args.no_tracemalloc:
        tracemalloc.start()
    samples: list[tuple[float, int, int, int]] = []  # (mission s, rss KiB, traced B, struct B)
    next_sample = [0.0]
    wall0 = time.monotonic()
    print("| mission time (min) | phase | RSS (MiB) | tracemalloc current (MiB) "
          "| log + events (KiB) | wall (s) |")
    print("|---:|---|---:|---:|---:|---:|")

    def sample(mission: Mission, t: float) -> None:
        traced = tracemalloc.get_traced_memory()[0] if tracemalloc.is_tracing() else 0
        row = (t, rss_kib(), traced, structures_bytes(mission))
        samples.append(row)
        print(f"| {t / 60:5.1f} | {mission.phase} | {row[1] / 1024:7.1f} | "
              f"{row[2] / 2**20:7.2f} | {row[3] / 1024:8.1f} | "
              f"{time.monotonic() - wall0:6.0f} |", flush=True)

    def on_tick(mission: Mission, state, _commands) -> None:  # noqa: ANN001
        if state.time_s >= next_sample[0]:
            sample(mission, state.time_s)
            next_sample[0] += args.every_s

    mission = Mission(cfg)
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        path = Path(tmp) / "mission.mcap"
        with RunRecorder(McapRecorder(path, metadata={"config": cfg.raw}), mission) as rec:
            summary = run_mission(mission, InProcessTransport(cfg), recorder=rec,
                                  on_tick=on_tick)
        sample(mission, mission.log.last_time_s or 0.0)
        size_mib = path.stat().st_size / 2**20
    later = [s for s in samples if s[0] >= args.warmup_s]
    ts = [s[0] for s in later]
    print()
    print(f"mission: {summary.get('phase')} after {samples[-1][0]:.0f} s "
          f"({mission.log.ticks.count} ticks, {mission.events.total} events; "
          f"MCAP {size_mib:.0f} MiB), wall {time.monotonic() - wall0:.0f} s")
    print(f"slopes over mission time {args.warmup_s:g} s .. {samples[-1][0]:.0f} s "
          f"({len(later)} samples):")
    print(f"  RSS                 {slope(ts, [s[1] * 1024 for s in later]) / 1024:8.3f} "
          "kB per mission second")
    if not args.no_tracemalloc:
        print(f"  tracemalloc current {slope(ts, [s[2] for s in later]) / 1024:8.3f} "
              "kB per mission second")
    print(f"  log + events        {slope(ts, [s[3] for s in later]) / 1024:8.3f} "
          "kB per mission second")
    return 0


if __name__ == "__main__":
    sys.exit(main())
