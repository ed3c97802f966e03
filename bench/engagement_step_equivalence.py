"""``engagement_step`` of two trees stepped side by side over long closed-loop runs: every
tick's velocity commands, ready flags and state (progress, statuses, events, astern
speeds, misses, ready times, retry times, pending passes, the latency estimate and its
evidence) must be equal, bit for bit (issue 12: the tick's computation as arrays must not
change what it computes).

Each tree runs in its own child process (``python`` this file with the tree first on the
path, ``BENCH_FLEET_TREE`` set as ``bench/bench_fleet_engagement.py`` does): the fleet-scale
scenario of ``bench/fleet_scale.py`` (the 60 m x 40 m barge) at each N, the starts moved by
a seeded random offset, both vessel responses; the boats follow their commands through a
simple closed loop in this file (heading lag, astern when told to back off, a vessel that
is ready latches a few ticks later), so passes are missed, re-planned and latched; the
poses without measurement times (repeats guessed) or each with its own (``jitter``). The
child prints one digest per tick; the parent compares them and names the first tick and
field that differ.

Usage: ``python bench/engagement_step_equivalence.py --old DIR [--sizes 16,64]
[--ticks 1200] [--seeds 1,2] [--responses ardupilot,ideal] [--pose-times same,jitter]``.
Exit 0 if every run agrees.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(os.environ.get("BENCH_FLEET_TREE") or Path(__file__).resolve().parents[1])
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))


def _fields(state: Any) -> dict[str, bytes]:
    """The state's per-tick outputs as bytes, field by field (the plans are compared by
    their effect: the commands)."""
    link = state.link
    out = {name: pickle.dumps(getattr(state, name), protocol=4) for name in (
        "progress_s", "status", "events", "astern_speed_mps", "misses", "ready_since_s",
        "next_try_s", "pending_pass", "passes", "t_origin_s", "failure_notes")}
    if link is not None:
        out["link"] = pickle.dumps((link.latency_s, link.cost.tobytes(), link.timing_error_s,
                                    link.sent, link.cmd_t.tobytes()), protocol=4)
    return out


def _run(n: int, ticks: int, seed: int, response: str,
         jitter: bool) -> tuple[list[dict[str, str]], dict[str, int]]:
    """One closed-loop run in this process's tree: per tick the digest of each output
    (``jitter``: each pose with its own measurement time, up to 40 ms old, as a MAVLink
    transport reports them), and how often each event came (what the run exercised)."""
    import dataclasses

    from bench.bench_fleet_engagement import scenario
    from controllers.engagement import engagement_step, start_engagement

    with tempfile.TemporaryDirectory(prefix="engagement_equivalence_") as tmp:
        sc = scenario(n, Path(tmp))
    rng = np.random.default_rng(seed)
    ecfg = dataclasses.replace(sc.ecfg, vessel_response=response)
    poses = sc.poses.copy()
    poses[:, :2] += rng.uniform(-1.5, 1.5, (n, 2))
    poses[:, 2] += rng.uniform(-0.6, 0.6, n)
    state = start_engagement(ecfg, poses, sc.targets, sc.hull, sc.vmax, sc.rmin, sc.k_u)
    latched = np.zeros(n, bool)
    ready_ticks = np.zeros(n, int)
    T = ecfg.control_period_s
    rows = []
    seen: dict[str, int] = {}
    for k in range(ticks):
        times = k * T - rng.uniform(0.0, 0.04, n) if jitter else None
        v, ready, state = engagement_step(state, k * T, poses, latched, sc.hull, sc.targets,
                                          pose_times_s=times)
        digest = {"v": v.tobytes(), "ready": ready.tobytes(), **_fields(state)}
        rows.append({key: hashlib.sha1(val).hexdigest()[:16] for key, val in digest.items()})
        for _, kind, _ in state.events:
            seen[kind] = seen.get(kind, 0) + 1
        ready_ticks = np.where(ready, ready_ticks + 1, 0)
        latched |= ready_ticks >= 3 + (np.arange(n) % 5)  # a grab closes a few ticks later
        poses = _follow(poses, v, np.asarray(state.astern_speed_mps or (0.0,) * n), sc.vmax,
                        latched, T)
    seen["latched at the end"] = int(latched.sum())
    return rows, seen


def _follow(poses: np.ndarray, v: np.ndarray, astern: np.ndarray, v_max: np.ndarray,
            latched: np.ndarray, T: float) -> np.ndarray:
    """The boats one period on: towards the commanded direction with a heading lag (half
    the error per period), at the commanded speed (top speed at most), astern on their
    heading when told to back off; latched boats stay."""
    out = poses.copy()
    speed = np.minimum(np.hypot(v[:, 0], v[:, 1]), v_max)
    want = np.arctan2(v[:, 1], v[:, 0])
    err = np.mod(want - poses[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    th = np.where(speed > 1e-9, poses[:, 2] + 0.5 * err, poses[:, 2])
    speed = np.where(astern > 0.0, -astern, speed)
    out[:, 0] += speed * np.cos(th) * T
    out[:, 1] += speed * np.sin(th) * T
    out[:, 2] = th
    return np.where(latched[:, None], poses, out)


def _child(args: argparse.Namespace) -> None:
    import controllers

    assert Path(controllers.__file__).resolve().is_relative_to(_ROOT.resolve()), (
        controllers.__file__, _ROOT)
    rows, seen = _run(args.n, args.ticks, args.seed, args.response, args.jitter)
    print(json.dumps({"rows": rows, "events": seen}))


def _in_tree(tree: Path, n: int, ticks: int, seed: int, response: str,
             jitter: bool) -> dict[str, Any]:
    env = dict(os.environ, BENCH_FLEET_TREE=str(tree), PYTHONPATH=str(tree))
    out = subprocess.run(
        [sys.executable, __file__, "--child", "--n", str(n), "--ticks", str(ticks), "--seed",
         str(seed), "--response", response] + (["--jitter"] if jitter else []), env=env,
        check=True, capture_output=True, text=True).stdout
    return json.loads(out.splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path)
    ap.add_argument("--sizes", default="16,64")
    ap.add_argument("--ticks", type=int, default=1200)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--responses", default="ardupilot,ideal")
    ap.add_argument("--pose-times", default="same,jitter",
                    help="same: no pose times (repeats guessed); jitter: per-vessel times")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--jitter", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--response", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        _child(a)
        return 0
    if a.old is None:
        ap.error("--old DIR is required")
    bad = 0
    for n in (int(s) for s in a.sizes.split(",")):
        for seed in (int(s) for s in a.seeds.split(",")):
            for response, pt in itertools.product(a.responses.split(","),
                                                  a.pose_times.split(",")):
                got = _in_tree(_ROOT, n, a.ticks, seed, response, pt == "jitter")
                new = got["rows"]
                old = _in_tree(a.old.resolve(), n, a.ticks, seed, response,
                               pt == "jitter")["rows"]
                diff = [(k, key) for k, (x, y) in enumerate(zip(new, old, strict=True))
                        for key in sorted(set(x) | set(y)) if x.get(key) != y.get(key)]
                first = f"first difference: tick {diff[0][0]} field {diff[0][1]}" if diff \
                    else "identical"
                print(f"N={n} seed={seed} {response} pose times {pt}: {len(new)} ticks, {first} "
                      f"({len(diff)} differing fields); events {got['events']}", flush=True)
                bad += bool(diff)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
