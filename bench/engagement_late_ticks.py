"""The engagement's late ticks at fleet scale, in process (issue 12): the fleet-scale
scenario's mission (``bench/fleet_scale.py``: the barge, N boats not armed, so they stay
put) in its engage phase with the docking plan, each tick the mission's own
``_observe_geometry`` + ``_phase_engage`` over the runner's off-tick planner
(``gcs.planner.off_tick_planner``: a ``ProcessPlanner`` worker process), paced at the
control period in wall time (the worker plans while the ticks run, as over MAVLink).

Per tick: the tick thread's CPU (``time.thread_time``) and wall time, and what it did
(a plan handed over, a job asked for, the plans changed, events). Printed: p50 / p99 /
max, the ticks over ``--over-ms`` and their tags; ``--profile``: each tick under cProfile,
the top functions of the ticks over ``--over-ms`` (cProfile inflates every tick).

``--replan-every S``: every S seconds one vessel's target moves 10 cm (a re-plan asked
of the worker and, when it comes, taken in: the hand-over); ``--no-pace``: ticks back to
back. ``--handover REPS``: the tick that takes a re-plan in, timed REPS times from the same
held state (the plan made on ``gcs.planner.WorkerPlanner``, as a planner off the tick hands
it over), and the held tick beside it.

``BENCH_FLEET_TREE`` / ``PYTHONPATH``: time another tree (the bench imports that tree's
``gcs`` / ``controllers``); ``--compare-tree DIR``: this tree and DIR in alternating child
processes, ``--rounds`` rounds (per round: p50 / p99 / max, the slow ticks and per-tag
figures; with ``--handover``: a table of both trees' medians and minima).

Usage: ``python bench/engagement_late_ticks.py [--n 240] [--seconds 60] [--over-ms 20]
[--replan-every 6] [--no-pace] [--profile] [--handover REPS] [--compare-tree DIR
--rounds 2]``.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import hashlib
import io
import json
import os
import pickle
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(os.environ.get("BENCH_FLEET_TREE") or Path(__file__).resolve().parents[1])
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))


def _mission(n: int, tmp: Path) -> tuple[Any, Any]:
    """The fleet-scale mission in its engage phase with the docking plan (cached per tree),
    and the FleetState at the start poses."""
    from bench.bench_fleet_engagement import scenario
    from bench.fleet_scale import _fleet_state, load_scenario
    from gcs.mission import Mission
    from gcs.planner import off_tick_planner

    _, cfg = load_scenario(n, tmp)
    sc = scenario(n, tmp)
    state = _fleet_state(cfg)
    key = hashlib.sha1(str(_ROOT).encode()).hexdigest()[:10]
    cache = Path(tempfile.gettempdir()) / f"engagement_late_ticks_{key}_{n}.pkl"
    mission = Mission(cfg)
    mission.attachment_body = sc.targets
    mission.latched_body = [p.copy() for p in sc.targets]
    if cache.exists():
        with cache.open("rb") as f:
            mission._engagement = pickle.load(f)
    else:
        mission._start_engagement(state, state.object)
        with cache.open("wb") as f:
            pickle.dump(mission._engagement, f)
    mission.planner = off_tick_planner(n, cfg.mission.control_period_s)
    mission.phase = "engage"
    mission.start_time_s = mission.phase_started_s = mission.engage_started_s = None
    return mission, state


def run(n: int, seconds: float, over_ms: float, profile: bool,
        replan_every_s: float = 0.0, pace: bool = True) -> dict[str, Any]:
    """One run: the per-tick CPU / wall, tags, and the profiles of the slow ticks.
    ``replan_every_s`` > 0: that often one vessel's target moves 10 cm (the next vessel
    each time), so the engagement asks the worker for a re-plan of it and takes the plan
    in when it comes (the hand-over). ``pace`` False: the ticks back to back (CPU only)."""
    with tempfile.TemporaryDirectory(prefix="engagement_late_ticks_") as tmp:
        mission, fleet = _mission(n, Path(tmp))
    period = 0.05
    planner = mission.planner
    if hasattr(planner.backend, "wait_ready"):
        planner.backend.wait_ready(60.0)
    ticks: list[dict[str, Any]] = []
    profiles: list[str] = []
    try:
        start = time.perf_counter()
        k = 0
        while k * period < seconds:
            due = start + k * period
            if pace and (now := time.perf_counter()) < due:
                time.sleep(due - now)
            t = k * period
            every = max(1, round(replan_every_s / period)) if replan_every_s > 0 else 0
            if every and k and k % every == 0:
                mission.attachment_body = mission.attachment_body.copy()
                mission.attachment_body[(k // every) % n, 0] += 0.1
            vs = tuple(dataclasses.replace(v, time_s=t) for v in fleet.vessels)
            st = dataclasses.replace(fleet, time_s=t, vessels=vs)
            st = dataclasses.replace(st, object=dataclasses.replace(st.object, time_s=t))
            eng0 = mission._engagement
            prof = cProfile.Profile() if profile else None
            c0, w0 = time.thread_time(), time.perf_counter()
            if prof is not None:
                prof.enable()
            mission._observe_geometry(st, st.object)
            mission._phase_engage(st, st.object)
            if prof is not None:
                prof.disable()
            cpu_ms = 1e3 * (time.thread_time() - c0)
            wall_ms = 1e3 * (time.perf_counter() - w0)
            eng = mission._engagement
            tags = []
            if eng0.plan_job is not None and eng.plan_job is None:
                tags.append("handover")
            if eng.plan_job is not None and eng.plan_job is not eng0.plan_job:
                tags.append("ask")
            if eng.plan_job is not None:
                tags.append("held")
            if eng.plans is not eng0.plans and eng.plans != eng0.plans:
                tags.append("plans")
            if eng.events:
                tags.append(f"events{len(eng.events)}")
            ticks.append({"k": k, "cpu": cpu_ms, "wall": wall_ms, "tags": tags})
            if prof is not None and (cpu_ms > over_ms or "handover" in tags
                                     or "plans" in tags or "ask" in tags):
                s = io.StringIO()
                pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(25)
                profiles.append(f"tick {k} ({cpu_ms:.1f} ms, {tags}):\n{s.getvalue()}")
            k += 1
    finally:
        planner.close()
    return {"ticks": ticks, "profiles": profiles}


def handover(n: int, reps: int) -> dict[str, Any]:
    """The tick that takes a re-plan in, repeated: the fleet-scale plan stepped 5 ticks,
    one target moved 10 cm (a halt, then a re-plan of that vessel asked for and held),
    the plan made on this tree's ``gcs.planner.WorkerPlanner`` (as the runner's planner
    hands it over), then ``reps`` times the same hand-over tick from the same held state
    (and, for reference, the held tick), CPU ms each (``time.thread_time``)."""
    from bench.bench_fleet_engagement import plan, scenario
    from controllers.engagement import engagement_step
    from gcs.planner import WorkerPlanner

    with tempfile.TemporaryDirectory(prefix="engagement_late_ticks_") as tmp:
        sc = scenario(n, Path(tmp))
    key = hashlib.sha1(str(_ROOT).encode()).hexdigest()[:10]
    cache = Path(tempfile.gettempdir()) / f"engagement_late_ticks_step_{key}_{n}.pkl"
    if cache.exists():
        with cache.open("rb") as f:
            state = pickle.load(f)
    else:
        state, _ = plan(sc)
        with cache.open("wb") as f:
            pickle.dump(state, f)
    period = sc.ecfg.control_period_s
    latched = np.zeros(n, bool)
    targets = sc.targets.copy()

    def step(st: Any, planner: Any, tg: np.ndarray, k: int) -> Any:
        return engagement_step(st, k * period, sc.poses, latched, sc.hull, tg,
                               planner=planner)[2]

    def never(job: Any) -> None:
        return None

    for k in range(5):
        state = step(state, None, targets, k)
    targets[0, 0] += 0.1
    for k in range(5, 8):  # the halt, then the re-plan asked for (held)
        state = step(state, never, targets, k)
    assert state.plan_job is not None
    worker = WorkerPlanner()
    assert worker(state.plan_job) is None and worker.wait(600.0)
    planned = worker(state.plan_job)
    out: dict[str, list[float]] = {"handover": [], "held": []}
    for _ in range(reps):
        for name, planner in (("handover", lambda job: planned), ("held", never)):
            c0 = time.thread_time()
            after = step(state, planner, targets, 8)
            out[name].append(1e3 * (time.thread_time() - c0))
            assert (after.plan_job is None) == (name == "handover")
    return out


def summary(got: dict[str, Any], over_ms: float) -> str:
    cpu = np.array([x["cpu"] for x in got["ticks"]])
    wall = np.array([x["wall"] for x in got["ticks"]])
    lines = [f"{len(cpu)} ticks: CPU p50 {np.median(cpu):.2f} p99 {np.percentile(cpu, 99):.2f} "
             f"max {cpu.max():.2f} ms; wall p50 {np.median(wall):.2f} p99 "
             f"{np.percentile(wall, 99):.2f} max {wall.max():.2f} ms; "
             f"over {over_ms:g} ms CPU: {int((cpu > over_ms).sum())}"]
    med = [float(np.median(cpu[i:i + 100])) for i in range(0, len(cpu), 100)]
    lines.append("  CPU median per 100 ticks: " + " ".join(f"{m:.1f}" for m in med))
    for x in got["ticks"]:
        if x["cpu"] > over_ms or x["wall"] > 2 * over_ms:
            lines.append(f"  tick {x['k']}: CPU {x['cpu']:.1f} wall {x['wall']:.1f} ms {x['tags']}")
    counts: dict[str, list[tuple[float, float]]] = {}
    for x in got["ticks"]:
        for tag in x["tags"] or ["-"]:
            counts.setdefault(tag.rstrip("0123456789"), []).append((x["cpu"], x["wall"]))
    for tag, v in sorted(counts.items()):
        c, w = np.array(v).T
        lines.append(f"  tag {tag}: {len(v)} ticks, CPU p50 {np.median(c):.2f} max "
                     f"{c.max():.2f} ms, wall p50 {np.median(w):.2f} max {w.max():.2f} ms")
    return "\n".join(lines)


def compare(n: int, seconds: float, over_ms: float, other: Path, rounds: int,
            replan_every_s: float = 0.0, pace: bool = True) -> str:
    trees = {"this": Path(__file__).resolve().parents[1], "other": other.resolve()}
    out = []
    for r in range(rounds):
        for version in (("this", "other") if r % 2 == 0 else ("other", "this")):
            env = dict(os.environ, BENCH_FLEET_TREE=str(trees[version]),
                       PYTHONPATH=str(trees[version]))
            res = subprocess.run(
                [sys.executable, __file__, "--child", "--n", str(n), "--seconds",
                 str(seconds), "--over-ms", str(over_ms), "--replan-every",
                 str(replan_every_s)] + ([] if pace else ["--no-pace"]),
                env=env, check=True, capture_output=True, text=True).stdout
            got = json.loads(res.splitlines()[-1])
            out.append(f"round {r} {version} ({trees[version]}): {summary(got, over_ms)}")
            print(out[-1], file=sys.stderr, flush=True)
    return "\n".join(out)


def compare_handover(n: int, reps: int, other: Path, rounds: int) -> str:
    """:func:`handover` in this tree and ``other``, alternating child processes per round;
    per tree the median and minimum over all repetitions."""
    trees = {"this": Path(__file__).resolve().parents[1], "other": other.resolve()}
    got: dict[str, dict[str, list[float]]] = {v: {"handover": [], "held": []} for v in trees}
    for r in range(rounds):
        for version in (("this", "other") if r % 2 == 0 else ("other", "this")):
            env = dict(os.environ, BENCH_FLEET_TREE=str(trees[version]),
                       PYTHONPATH=str(trees[version]))
            res = subprocess.run(
                [sys.executable, __file__, "--child", "--n", str(n), "--handover", str(reps)],
                env=env, check=True, capture_output=True, text=True).stdout
            one = json.loads(res.splitlines()[-1])
            for key in one:
                got[version][key] += one[key]
            print(f"round {r} {version}: hand-over median "
                  f"{np.median(one['handover']):.2f} ms, held {np.median(one['held']):.2f} ms",
                  file=sys.stderr, flush=True)
    lines = ["| N | tree | hand-over tick CPU median / min (ms) | held tick median / min "
             "(ms) |", "|---:|---|---:|---:|"]
    for version, tree in trees.items():
        h, d = got[version]["handover"], got[version]["held"]
        lines.append(f"| {n} | {version} ({tree}) | {np.median(h):.2f} / {min(h):.2f} | "
                     f"{np.median(d):.2f} / {min(d):.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=240)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--over-ms", type=float, default=20.0)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--no-pace", action="store_true", help="ticks back to back")
    ap.add_argument("--replan-every", type=float, default=0.0,
                    help="seconds between target moves of 10 cm (re-plans); 0: none")
    ap.add_argument("--compare-tree", type=Path, default=None)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--handover", type=int, default=0, metavar="REPS",
                    help="time the hand-over tick REPS times (with --compare-tree: "
                    "interleaved child processes)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.handover and (a.child or a.compare_tree is None):
        got = handover(a.n, a.handover)
        print(json.dumps(got))
        return 0
    if a.handover:
        print(compare_handover(a.n, a.handover, a.compare_tree, a.rounds))
        return 0
    if a.compare_tree is not None:
        print(compare(a.n, a.seconds, a.over_ms, a.compare_tree, a.rounds,
                      a.replan_every, not a.no_pace))
        return 0
    got = run(a.n, a.seconds, a.over_ms, a.profile, a.replan_every, not a.no_pace)
    if a.child:
        print(json.dumps({"ticks": got["ticks"]}))
        return 0
    print(summary(got, a.over_ms))
    for p in got["profiles"]:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
