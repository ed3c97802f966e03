"""The engagement at fleet scale, in process (issue 12): docking plan CPU seconds and the
engagement tick's computation (``engagement_step``) p50 / p99, on the scenario of
``bench/fleet_scale.py`` (the 60 m x 40 m barge, N boats on two rings; targets from the
pose generator's ``paper`` climb, cached in the temporary directory).

The tick: ``engagement_step`` at 20 Hz of plan time with the vessels where they start and
the hull where it was planned (the fleet-scale run's boats are not armed: they stay put),
``--ticks`` ticks after one warm-up tick; CPU time (``time.process_time``) per tick.

``--compare-tree DIR`` (a checkout of another version, e.g. ``git archive <commit>``):
per N and round, this tree and DIR each run the same measurement in a child process
(``python`` this file with DIR's packages first on the path), the order alternating from
round to round (``--rounds``); printed per N and version: the docking plan CPU seconds
(the minimum over rounds) and the tick p50 / p99 (median over rounds), and the ratios.
``--reuse-plan`` (with ``--compare-tree``): each version plans once per N (its first
round) and later rounds step the state it planned (tick comparisons without re-planning).

``--off-tick``: the plan off the control tick, on a worker thread
(``gcs.planner.WorkerPlanner``) and in a worker process (``gcs.planner.ProcessPlanner``,
``--planners thread,process``, interleaved: every planner once per N and round, the order
alternating, ``--rounds``): ``engagement_step`` back to back (no sleep) from
``start_engagement`` until the plan has come, then ``--ticks`` more; printed per N and
planner (medians over rounds): the plan's wall seconds, the held ticks (heading holds while
the worker plans) and the tick wall-clock p50 / p99 / max in ms while the worker plans (a
thread shares the GIL with it) and after, the tick thread's CPU, and this process's CPU.

Usage: ``python bench/bench_fleet_engagement.py [--sizes 16,64,128,240] [--ticks 100]
[--compare-tree DIR [--rounds 3] [--reuse-plan]] [--off-tick [--planners thread,process]]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import pickle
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

from bench.fleet_scale import _fleet_state, load_scenario  # noqa: E402

DEFAULT_SIZES = (16, 64, 128, 240)


@dataclasses.dataclass
class Scenario:
    n: int
    ecfg: Any
    poses: np.ndarray
    targets: np.ndarray
    hull: np.ndarray
    vmax: np.ndarray
    rmin: np.ndarray
    k_u: np.ndarray


def _planner_sources_digest() -> str:
    """A digest of the pose generator's sources in the tree being timed: the cached targets
    of one tree's pose generator are never used by another (a stale cache once made the
    planner plan for the targets of a pose generator that had been fixed)."""
    import hashlib

    import controllers.attachment
    import gcs.mission_control

    h = hashlib.sha256()
    for f in sorted(Path(controllers.attachment.__file__).parent.glob("*.py")) + [
            Path(gcs.mission_control.__file__)]:
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def scenario(n: int, directory: Path) -> Scenario:
    """The fleet-scale scenario of N boats with the paper plan's targets (cached per
    pose-generator version)."""
    from controllers.kinematics import min_turn_radius_m
    from gcs.controller_settings import engagement_config
    from gcs.mission_control import plan_attachment

    _, cfg = load_scenario(n, directory)
    cache = Path(tempfile.gettempdir()) / (
        f"bench_fleet_engagement_targets_{n}_{_planner_sources_digest()}.npy")
    state = _fleet_state(cfg)
    if cache.exists():
        body = np.load(cache)
    else:
        body = plan_attachment(cfg, state, state.object).poses_body
        np.save(cache, body)
    vs = cfg.vessels
    return Scenario(
        n=n, ecfg=engagement_config(cfg),
        poses=np.array([v.start_pose_world for v in vs], float),
        targets=np.asarray(body, float).copy(),  # the object at the origin: body = world
        hull=np.asarray(cfg.object.hull.vertices_m, float).copy(),
        vmax=np.array([v.max_speed_mps for v in vs]),
        rmin=np.array([min_turn_radius_m(v.length_L_m, v.max_rudder_rad) for v in vs]),
        k_u=np.array([v.heading_gain_K_u for v in vs]))


def plan(sc: Scenario) -> tuple[Any, float]:
    """The docking plan and its CPU seconds."""
    from controllers.engagement import start_engagement

    c0 = time.process_time()
    st = start_engagement(sc.ecfg, sc.poses, sc.targets, sc.hull, sc.vmax, sc.rmin, sc.k_u)
    return st, time.process_time() - c0


def tick_times(sc: Scenario, state: Any, ticks: int, step: Any = None) -> tuple[np.ndarray,
                                                                                 Any]:
    """CPU ms of ``ticks`` engagement ticks (after one warm-up tick) and the last state."""
    from controllers.engagement import engagement_step

    step = engagement_step if step is None else step
    latched = np.zeros(sc.n, bool)
    period = sc.ecfg.control_period_s
    _, _, state = step(state, 0.0, sc.poses, latched, sc.hull, sc.targets)
    out = np.empty(ticks)
    for k in range(ticks):
        c0 = time.process_time()
        _, _, state = step(state, (k + 1) * period, sc.poses, latched, sc.hull, sc.targets)
        out[k] = time.process_time() - c0
    return 1e3 * out, state


def run(sizes: list[int], ticks: int) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_fleet_engagement_") as tmp:
        for n in sizes:
            sc = scenario(n, Path(tmp))
            state, dock_s = plan(sc)
            ms, _ = tick_times(sc, state, ticks)
            rows.append({"n": n, "version": "this", "dock_s": dock_s,
                         "p50": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
                         "max": float(ms.max())})
            print(f"  n={n}: plan {dock_s:.2f} s, tick p50 {rows[-1]['p50']:.2f} ms",
                  file=sys.stderr, flush=True)
    return rows


def off_tick(sizes: list[int], ticks: int, planners: list[str], rounds: int) -> str:
    """The plan off the control tick on each of ``planners`` (``thread``:
    ``gcs.planner.WorkerPlanner``; ``process``: ``gcs.planner.ProcessPlanner``, started and
    ready before the clock starts, as the runner starts it with the mission), interleaved:
    per N and round every planner once, the order alternating from round to round. Per N
    and planner the median over rounds of each column (wall ms per tick; the tick thread's
    own CPU ms per tick; this process's CPU seconds over the held ticks, which leaves out a
    worker process's)."""
    lines = ["| N | planner | plan wall (s) | held ticks | tick while planning p50 / p99 / max "
             "(ms) | tick after p50 / p99 (ms) | tick thread CPU while planning p50 / p99 "
             "(ms) | GCS process CPU while planning (s) |",
             "|---:|---|---:|---:|---|---|---|---:|"]
    with tempfile.TemporaryDirectory(prefix="bench_fleet_engagement_") as tmp:
        for n in sizes:
            sc = scenario(n, Path(tmp))
            got: dict[str, list[dict[str, float]]] = {k: [] for k in planners}
            for r in range(rounds):
                for kind in (planners if r % 2 == 0 else planners[::-1]):
                    got[kind].append(_off_tick_case(sc, kind, ticks))
                    print(f"  n={n} round {r} {kind}: {got[kind][-1]}", file=sys.stderr,
                          flush=True)
            for kind in planners:
                m = {key: float(np.median([x[key] for x in got[kind]])) for key in got[kind][0]}
                lines.append(
                    f"| {n} | {kind} | {m['plan_wall_s']:.2f} | {m['held']:.0f} | "
                    f"{m['held_p50']:.2f} / {m['held_p99']:.2f} / {m['held_max']:.2f} | "
                    f"{m['after_p50']:.2f} / {m['after_p99']:.2f} | {m['cpu_p50']:.2f} / "
                    f"{m['cpu_p99']:.2f} | {m['proc_cpu_s']:.2f} |")
                print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


def _off_tick_case(sc: Scenario, kind: str, ticks: int) -> dict[str, float]:
    """One measurement: ``engagement_step`` back to back from ``start_engagement`` until the
    plan (on the ``kind`` planner) has come, then ``ticks`` more."""
    from controllers.engagement import engagement_step, start_engagement
    from gcs.planner import ProcessPlanner, WorkerPlanner

    worker: Any = WorkerPlanner() if kind == "thread" else ProcessPlanner()
    if kind == "process":
        worker.wait_ready(60.0)  # started ahead, as the runner starts it with the mission
    try:
        latched = np.zeros(sc.n, bool)
        w0, p0 = time.perf_counter(), time.process_time()
        state = start_engagement(sc.ecfg, sc.poses, sc.targets, sc.hull, sc.vmax, sc.rmin,
                                 sc.k_u, planner=worker)
        held: list[float] = []
        after: list[float] = []
        cpu: list[float] = []
        k, plan_wall, proc_cpu = 0, 0.0, 0.0
        while len(after) < ticks:
            c0, t0 = time.thread_time(), time.perf_counter()
            _, _, state = engagement_step(state, k * sc.ecfg.control_period_s, sc.poses,
                                          latched, sc.hull, sc.targets, planner=worker)
            dt_ms = 1e3 * (time.perf_counter() - t0)
            k += 1
            if state.plan_job is not None:
                held.append(dt_ms)
                cpu.append(1e3 * (time.thread_time() - c0))
                continue
            if not plan_wall:
                plan_wall = time.perf_counter() - w0
                proc_cpu = time.process_time() - p0
                continue  # the tick that took the plan in
            after.append(dt_ms)
    finally:
        worker.close()
    h, c = np.array(held or [0.0]), np.array(cpu or [0.0])
    return {"plan_wall_s": plan_wall, "held": float(len(held)), "held_p50": float(np.median(h)),
            "held_p99": float(np.percentile(h, 99)), "held_max": float(h.max()),
            "after_p50": float(np.median(after)), "after_p99": float(np.percentile(after, 99)),
            "cpu_p50": float(np.median(c)), "cpu_p99": float(np.percentile(c, 99)),
            "proc_cpu_s": proc_cpu}


def child(n: int, ticks: int, reuse_plan: bool) -> dict[str, Any]:
    """One measurement of this process's tree (``BENCH_FLEET_TREE``): plan (or the plan
    this tree made before, with ``reuse_plan``) and tick."""
    key = hashlib.sha1(str(_ROOT).encode()).hexdigest()[:10]
    cache = Path(tempfile.gettempdir()) / f"bench_fleet_engagement_state_{key}_{n}.pkl"
    with tempfile.TemporaryDirectory(prefix="bench_fleet_engagement_") as tmp:
        sc = scenario(n, Path(tmp))
        dock_s = None
        if reuse_plan and cache.exists():
            with cache.open("rb") as f:
                state = pickle.load(f)
        else:
            state, dock_s = plan(sc)
            with cache.open("wb") as f:
                pickle.dump(state, f)
        ms, _ = tick_times(sc, state, ticks)
    return {"dock_s": dock_s, "ticks_ms": ms.tolist()}


def compare(sizes: list[int], ticks: int, other: Path, rounds: int,
            reuse_plan: bool) -> list[dict[str, Any]]:
    """This tree and ``other`` measured in alternating child processes per N and round."""
    trees = {"this": _ROOT, "other": other.resolve()}
    rows = []
    for n in sizes:
        got: dict[str, list[dict[str, Any]]] = {"this": [], "other": []}
        for r in range(rounds):
            for version in (("this", "other") if r % 2 == 0 else ("other", "this")):
                env = dict(os.environ, BENCH_FLEET_TREE=str(trees[version]),
                           PYTHONPATH=str(trees[version]))
                out = subprocess.run(
                    [sys.executable, __file__, "--child", "--sizes", str(n), "--ticks",
                     str(ticks)] + (["--reuse-plan"] if reuse_plan else []),
                    env=env, check=True, capture_output=True, text=True).stdout
                got[version].append(json.loads(out.splitlines()[-1]))
                print(f"  n={n} round {r} {version}: plan {got[version][-1]['dock_s']}, "
                      f"tick p50 {np.median(got[version][-1]['ticks_ms']):.2f} ms",
                      file=sys.stderr, flush=True)
        for version, runs in got.items():
            docks = [x["dock_s"] for x in runs if x["dock_s"] is not None]
            rows.append({"n": n, "version": version, "dock_s": min(docks) if docks else None,
                         "p50": float(np.median([np.median(x["ticks_ms"]) for x in runs])),
                         "p99": float(np.median([np.percentile(x["ticks_ms"], 99)
                                                 for x in runs])),
                         "max": float(max(max(x["ticks_ms"]) for x in runs))})
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| N | version | docking plan (CPU s) | tick p50 (CPU ms) | tick p99 | max |",
             "|---:|---|---:|---:|---:|---:|"]
    for r in rows:
        dock = "-" if r["dock_s"] is None else f"{r['dock_s']:.2f}"
        lines.append(f"| {r['n']} | {r['version']} | {dock} | {r['p50']:.2f} "
                     f"| {r['p99']:.2f} | {r['max']:.2f} |")
    by = {(r["n"], r["version"]): r for r in rows}
    for n in sorted({r["n"] for r in rows}):
        a, b = by.get((n, "other")), by.get((n, "this"))
        if a and b:
            plan_ratio = (f"{a['dock_s'] / b['dock_s']:.1f}x" if a["dock_s"] and b["dock_s"]
                          else "-")
            lines.append(f"\nN = {n}: other / this: docking plan {plan_ratio}, tick p50 "
                         f"{a['p50'] / b['p50']:.1f}x, p99 {a['p99'] / b['p99']:.1f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)))
    ap.add_argument("--ticks", type=int, default=100)
    ap.add_argument("--compare-tree", type=Path, default=None)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reuse-plan", action="store_true")
    ap.add_argument("--off-tick", action="store_true")
    ap.add_argument("--planners", default="thread,process",
                    help="with --off-tick: thread and/or process, interleaved per round")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    if a.child:
        print(json.dumps(child(sizes[0], a.ticks, a.reuse_plan)))
        return 0
    if a.off_tick:
        print(off_tick(sizes, a.ticks, a.planners.split(","), a.rounds))
        return 0
    if a.compare_tree is not None:
        rows = compare(sizes, a.ticks, a.compare_tree, a.rounds, a.reuse_plan)
    else:
        rows = run(sizes, a.ticks)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
