"""Docking with the ideal and the realistic (ArduPilot) boat model, over the same random starts.

The trials are ``bench_engagement.make_trials`` (the paper's 3 m x 2 m object, four vessels
5-30 m out with random headings, random valid targets, every 4th trial the fixed targets).
Each trial runs the ground station's own code path: :class:`gcs.mission.Mission` (with the
trial's targets in place of the pose generator's) over the in-process transport, i.e. the
simulator's autopilot and world, with ``[sim] vessel_model`` = ``ideal`` (the paper's eqs.
1-2) or ``ardupilot`` (ArduPilot Rover's speed and steering controllers on a hull with
inertia and drag, servo grippers that ACK anywhere). Engagement ends when every vessel is
latched (the mission moves on to manipulate) or fails.

Per model it prints: trials, latch rate, trials with a hull intrusion / a contact, failed
passes, median and p90 latch time, and latch time over the Dubins bound (the shortest
Dubins path at the minimum turn radius, at the vessel's top speed)::

    python bench/bench_docking_models.py [--trials 100] [--seed 0] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from asv_interface.config import MissionConfig, load_config  # noqa: E402
from bench.bench_engagement import LENGTH_L, MAX_RUDDER, MAX_SPEED, make_trials  # noqa: E402
from controllers.dubins import dubins_length_m  # noqa: E402
from controllers.kinematics import min_turn_radius_m  # noqa: E402
from gcs.mission import Mission  # noqa: E402
from gcs.transport_inproc import InProcessTransport  # noqa: E402

MODELS = ("ideal", "ardupilot")
TIME_LIMIT_S = 180.0


class TrialMission(Mission):
    """The mission with given attachment poses (body frame = world: object at the origin)."""

    def __init__(self, cfg: MissionConfig, targets_body: np.ndarray) -> None:
        super().__init__(cfg)
        self._trial_targets = np.asarray(targets_body, float)

    def _phase_plan(self, state, obj):  # type: ignore[override]
        self.attachment_body = self._trial_targets.copy()
        self._start_engagement(state, obj)
        self._set_phase("engage", state.time_s)
        self.engage_started_s = state.time_s
        return self._phase_engage(state, obj)


def trial_config(base: MissionConfig, starts: np.ndarray, model: str) -> MissionConfig:
    vessels = tuple(dataclasses.replace(v, start_pose_world=np.array(s, float),
                                        max_speed_mps=MAX_SPEED, length_L_m=LENGTH_L,
                                        max_rudder_rad=MAX_RUDDER)
                    for v, s in zip(base.vessels, starts, strict=True))
    return dataclasses.replace(
        base, vessels=vessels,
        sim=dataclasses.replace(base.sim, vessel_model=model,
                                gripper="servo" if model == "ardupilot" else "sensing"),
        engagement=dataclasses.replace(base.engagement, timeout_s=TIME_LIMIT_S),
        mission=dataclasses.replace(base.mission, max_duration_s=TIME_LIMIT_S + 10.0))


def run_trial(args: tuple[np.ndarray, np.ndarray, str]) -> dict:
    starts, targets, model = args
    cfg = trial_config(load_config(_ROOT / "configs" / "paper.toml"), starts, model)
    m = TrialMission(cfg, targets)
    t = InProcessTransport(cfg)
    period = cfg.mission.control_period_s
    while not m.finished and m.phase not in ("manipulate", "hold"):
        t.apply(m.step(t.observe()))
        t.advance(period)
    t0 = m.engage_started_s or 0.0
    latch = np.array([np.nan if x is None else x for x in m.latch_time_s], float)
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    bound = np.array([dubins_length_m(s, g, rmin) / MAX_SPEED
                      for s, g in zip(starts, targets, strict=True)])
    del t0
    return {
        "latch_t": latch,
        "bound_s": bound,
        "intrusion_m": max(m.max_hull_intrusion_m, t.world.stats.max_hull_intrusion_m),
        "contacts": m.contact_events,
        "missed": sum(e.kind == "engagement" and ": missed:" in e.text for e in m.events),
        "failure": m.failure,
    }


def summarise(model: str, results: list[dict], wall_s: float) -> dict:
    lt = np.concatenate([r["latch_t"] for r in results])
    ratio = np.concatenate([r["latch_t"] / r["bound_s"] for r in results])
    ok = ~np.isnan(lt)

    def pct(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) if len(a) else math.nan

    return {
        "model": model,
        "trials": len(results),
        "latch_rate": float(ok.mean()) if len(ok) else math.nan,
        "trials_with_intrusion": sum(r["intrusion_m"] > 0 for r in results),
        "max_intrusion_m": max((r["intrusion_m"] for r in results), default=0.0),
        "trials_with_contact": sum(r["contacts"] > 0 for r in results),
        "missed_passes": sum(r["missed"] for r in results),
        "median_latch_s": pct(lt[ok], 50),
        "p90_latch_s": pct(lt[ok], 90),
        "median_ratio": pct(ratio[ok], 50),
        "p90_ratio": pct(ratio[ok], 90),
        "failures": [r["failure"] for r in results if r["failure"]],
        "wall_s": wall_s,
    }


def markdown_table(rows: list[dict]) -> str:
    out = ["| model | trials | latch rate | trials w/ intrusion (max m) | trials w/ contact | "
           "missed passes | latch s median / p90 | time / Dubins bound median / p90 | wall s |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['model']} | {r['trials']} | {100 * r['latch_rate']:.1f} % | "
            f"{r['trials_with_intrusion']} ({r['max_intrusion_m']:.3f}) | "
            f"{r['trials_with_contact']} | {r['missed_passes']} | "
            f"{r['median_latch_s']:.1f} / {r['p90_latch_s']:.1f} | "
            f"{r['median_ratio']:.2f} / {r['p90_ratio']:.2f} | {r['wall_s']:.0f} |")
    return "\n".join(out)


def run(trials: int, seed: int, jobs: int, models: tuple[str, ...] = MODELS) -> list[dict]:
    cases = make_trials(trials, seed)
    rows = []
    for model in models:
        t0 = time.time()
        work = [(s, g, model) for s, g in cases]
        if jobs > 1:
            with multiprocessing.get_context("spawn").Pool(jobs) as pool:
                results = pool.map(run_trial, work)
        else:
            results = [run_trial(w) for w in work]
        rows.append(summarise(model, results, time.time() - t0))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--models", default=",".join(MODELS))
    a = ap.parse_args(argv)
    rows = run(a.trials, a.seed, a.jobs, tuple(a.models.split(",")))
    print(markdown_table(rows))
    for r in rows:
        for f in r["failures"][:10]:
            print(f"{r['model']}: {f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
