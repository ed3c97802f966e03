"""Benchmark of the engagement methods ("paper" eq. 6, "docking") in closed loop.

Each trial: the paper's 3 m x 2 m object at the origin, 4 vessels starting 5-30 m from its
centre (outside the hull, >= 2 m apart, random headings, 2 m/s limit, L = 0.5 m, rudder
pi/4, K_u = 1), and either random valid targets (points on the hull >= 0.5 m apart, thrust
within +-60 deg of the face's inward normal, and a ranking exists in which no latched vessel
sits on a later vessel's approach line) or, every 4th trial, the paper's four fixed targets.
The engagement controller runs every 0.05 s, the vessels are stepped with dt = 0.01 s by
eqs. (1)-(2); a vessel flagged ``ready_to_latch`` requests a latch (the World's rule).

Two engines: ``batch`` (default) steps all trials at once with a vectorised replica of
``vehicle_sim.world.World`` for free vessels next to a static object (latched vessels do not
thrust during engagement, so the object never moves); ``world`` uses one ``World`` per
trial (slow; the smoke test checks that both agree).

Usage: ``python bench/bench_engagement.py [--trials N] [--seed S] [--jobs J] [--engine E]``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from controllers.angles import wrap_angle_rad  # noqa: E402
from controllers.dubins import dubins_length_m  # noqa: E402
from controllers.engagement import (  # noqa: E402
    EngagementConfig,
    engagement_step,
    start_engagement,
)
from controllers.hull import ConvexHull  # noqa: E402
from controllers.kinematics import min_turn_radius_m  # noqa: E402

N_VESSELS = 4
MAX_SPEED = 2.0
LENGTH_L = 0.5
MAX_RUDDER = math.pi / 4
K_U = 1.0
WORLD_DT = 0.01
CONTROL_DT = 0.05
TIME_LIMIT_S = 60.0
CAPTURE_M = 0.2
CONE_RAD = math.radians(60.0)
CONTACT_M = 0.3
FIXED_TARGETS = np.array(
    [
        [1.5, 0.6, math.pi],
        [1.5, -0.6, math.pi],
        [-0.6, 1.0, -math.pi / 2],
        [0.6, -1.0, math.pi / 2],
    ]
)


def paper_hull() -> ConvexHull:
    return ConvexHull.rectangle(3.0, 2.0)


def _ray_passes_near(target: np.ndarray, point: np.ndarray, length_m: float, radius: float) -> bool:
    out = -np.array([math.cos(target[2]), math.sin(target[2])])
    rel = point - target[:2]
    t = float(np.clip(rel @ out, 0.0, length_m))
    return float(np.linalg.norm(rel - t * out)) < radius


def targets_orderable(targets: np.ndarray, radius: float = 0.45) -> bool:
    """True if some docking order exists in which no latched vessel sits within ``radius`` of
    a later vessel's approach line (else the set cannot be docked by any straight final run).

    >>> targets_orderable(FIXED_TARGETS)
    True
    """
    n = len(targets)
    blocks = {
        (i, j)
        for i in range(n)
        for j in range(n)
        if i != j and _ray_passes_near(targets[i], targets[j, :2], 3.0, radius)
    }
    remaining = set(range(n))
    while remaining:  # i must go before j when j's latched vessel would block i
        free = [j for j in remaining if not any((i, j) in blocks for i in remaining if i != j)]
        if not free:
            return False
        remaining.remove(free[0])
    return True


def random_targets(rng: np.random.Generator, hull: ConvexHull, n: int) -> np.ndarray:
    """Random valid targets ``[x, y, thrust_heading]`` on the hull (see module docstring)."""
    while True:
        ss = rng.uniform(0.0, hull.perimeter_m, n)
        pts = np.array([hull.point_at(s) for s in ss])
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(n) * 1e9
        if d.min() < 0.5:
            continue
        th = []
        for s in ss:
            nrm = hull.inward_normals_at(s)[0]
            th.append(math.atan2(nrm[1], nrm[0]) + rng.uniform(-CONE_RAD, CONE_RAD))
        tg = np.c_[pts, np.asarray(wrap_angle_rad(np.array(th)))]
        if targets_orderable(tg):
            return tg


def random_starts(rng: np.random.Generator, hull: ConvexHull, n: int) -> np.ndarray:
    """Start poses 5-30 m from the object centre, outside the hull, >= 2 m apart."""
    while True:
        r = rng.uniform(5.0, 30.0, n)
        a = rng.uniform(-math.pi, math.pi, n)
        p = np.c_[r * np.cos(a), r * np.sin(a)]
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(n) * 1e9
        if d.min() < 2.0 or np.min(hull.signed_distance_m(p)) <= 0:
            continue
        return np.c_[p, rng.uniform(-math.pi, math.pi, n)]


def make_trials(trials: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    hull = paper_hull()
    out = []
    for k in range(trials):
        starts = random_starts(rng, hull, N_VESSELS)
        targets = FIXED_TARGETS.copy() if k % 4 == 0 else random_targets(rng, hull, N_VESSELS)
        out.append((starts, targets))
    return out


# --------------------------------------------------------------------------------------
# engines
# --------------------------------------------------------------------------------------


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)  # controllers.angles.wrap_angle_rad


class BatchWorld:
    """``World`` for B trials x n free vessels around a static object at the origin.

    Same arithmetic as ``World.step`` (eq. 2 tracker, exact eq. 1 arc, wrap), ``try_latch``
    (capture distance to the hull, cone of the face normal) and the scoring (hull intrusion of
    free vessels, contact events between pairs with at least one free vessel).
    """

    def __init__(self, starts: np.ndarray, hull: ConvexHull) -> None:
        self.pose = np.array(starts, float)  # (B, n, 3)
        b, n, _ = self.pose.shape
        self.hull = hull
        self.speed = np.zeros((b, n))
        self.rudder = np.zeros((b, n))
        self.setpoint = np.zeros((b, n, 2))
        self.latched = np.zeros((b, n), bool)
        self.max_intrusion = np.zeros(b)
        self.contacts = np.zeros(b, int)
        self._in_contact = np.zeros((b, n, n), bool)
        iu = np.triu_indices(n, 1)
        self._pairs = iu

    def try_latch(self, b: int, i: int) -> bool:
        if self.latched[b, i]:
            return True
        hull = self.hull
        p = self.pose[b, i, :2]
        if abs(float(hull.signed_distance_m(p))) > CAPTURE_M:
            return False
        s = hull.closest_param(p)
        th = float(wrap_angle_rad(self.pose[b, i, 2]))
        h = np.array([math.cos(th), math.sin(th)])
        best = max(float(h @ nrm) for nrm in hull.inward_normals_at(s))
        if math.degrees(math.acos(max(-1.0, min(1.0, best)))) > math.degrees(CONE_RAD) + 1e-9:
            return False
        c = hull.point_at(s)
        self.pose[b, i] = [c[0], c[1], th]
        self.latched[b, i] = True
        self.speed[b, i] = 0.0
        self.rudder[b, i] = 0.0
        return True

    def step(self, dt: float, active: np.ndarray) -> None:
        free = (~self.latched) & active[:, None]
        vx, vy = self.setpoint[..., 0], self.setpoint[..., 1]
        dem = np.hypot(vx, vy)
        moving = dem > 1e-12
        speed = np.where(moving, np.minimum(dem, MAX_SPEED), 0.0)
        err = _wrap(np.arctan2(vy, vx) - self.pose[..., 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = 2.0 * LENGTH_L * K_U * err / np.where(moving, speed, 1.0)
        rud = np.where(
            np.abs(ratio) > math.sin(MAX_RUDDER),
            np.copysign(MAX_RUDDER, ratio),
            np.arcsin(np.clip(ratio, -1.0, 1.0)),
        )
        rud = np.where(moving, rud, 0.0)
        self.speed = np.where(free, speed, self.speed)
        self.rudder = np.where(free, rud, self.rudder)
        u, d = self.speed, self.rudder
        x, y, th = self.pose[..., 0], self.pose[..., 1], self.pose[..., 2]
        omega = u * np.sin(d) / (2.0 * LENGTH_L)
        dth = omega * dt
        straight = np.abs(dth) < 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(straight, 0.0, u / np.where(straight, 1.0, omega))
        nth = th + dth
        nx = np.where(straight, x + u * dt * np.cos(th), x + r * (np.sin(nth) - np.sin(th)))
        ny = np.where(straight, y + u * dt * np.sin(th), y - r * (np.cos(nth) - np.cos(th)))
        nth = np.where(straight, th, _wrap(nth))
        self.pose = np.where(free[..., None], np.stack([nx, ny, nth], -1), self.pose)
        self._score(active)

    def _score(self, active: np.ndarray) -> None:
        b, n, _ = self.pose.shape
        free = ~self.latched
        pts = self.pose[..., :2].reshape(-1, 2)
        sd = np.atleast_1d(self.hull.signed_distance_m(pts)).reshape(b, n)
        intr = np.where(free & active[:, None], -sd, 0.0).max(axis=1)
        self.max_intrusion = np.maximum(self.max_intrusion, intr)
        ia, ib = self._pairs
        dist = np.linalg.norm(self.pose[:, ia, :2] - self.pose[:, ib, :2], axis=-1)
        counted = (free[:, ia] | free[:, ib]) & active[:, None]
        close = (dist < CONTACT_M) & counted
        was = self._in_contact[:, ia, ib]
        self.contacts += np.sum(close & ~was, axis=1)
        keep = np.where(counted, close, was)  # both latched: World skips the pair
        self._in_contact[:, ia, ib] = keep


def _new_passes(state) -> int:
    """Passes beyond the first (replans after a deviation, a miss or an infeasible schedule)."""
    return int(sum(max(0, p - 1) for p in state.passes))


def _simulate_batch(trials, method: str, progress: bool) -> list[dict]:
    hull = paper_hull()
    cfg = EngagementConfig(method=method)
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    starts = np.array([s for s, _ in trials])
    world = BatchWorld(starts, hull)
    bsz, n = starts.shape[:2]
    speeds, radii, gains = np.full(n, MAX_SPEED), np.full(n, rmin), np.full(n, K_U)
    states = [start_engagement(cfg, s, t, hull.vertices_m, speeds, radii, gains) for s, t in trials]
    latch_t = np.full((bsz, n), np.nan)
    active = np.ones(bsz, bool)
    substeps = int(round(CONTROL_DT / WORLD_DT))
    n_ctrl = int(round(TIME_LIMIT_S / CONTROL_DT))
    for k in range(n_ctrl + 1):
        t = k * CONTROL_DT
        for b in np.nonzero(active)[0]:
            v, ready, states[b] = engagement_step(
                states[b], t, world.pose[b], world.latched[b], hull.vertices_m, trials[b][1]
            )
            for i in np.nonzero(ready & ~world.latched[b])[0]:
                if world.try_latch(b, i):
                    latch_t[b, i] = t
            world.setpoint[b] = np.where(world.latched[b][:, None], 0.0, v)
            if world.latched[b].all():
                active[b] = False
        if not active.any() or k == n_ctrl:
            break
        for _ in range(substeps):
            world.step(WORLD_DT, active)
        if progress and k % 200 == 0:
            print(f"  [{method}] t={t:5.1f} s, {int(active.sum())} trials running", file=sys.stderr)
    return [
        {
            "latch_t": latch_t[b],
            "max_intrusion_m": float(world.max_intrusion[b]),
            "contact_events": int(world.contacts[b]),
            "new_passes": _new_passes(states[b]),
        }
        for b in range(bsz)
    ]


def _simulate_world(trials, method: str, progress: bool) -> list[dict]:
    from vehicle_sim.world import ObjectSpec, VesselSpec, World

    hull = paper_hull()
    cfg = EngagementConfig(method=method)
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    out = []
    for count, (starts, targets) in enumerate(trials):
        obj = ObjectSpec(hull, 1000.0, 1083.0, 0.25, 0.25)
        vs = [
            VesselSpec(
                f"v{i}",
                s,
                500.0,
                300.0,
                length_L_m=LENGTH_L,
                max_rudder_rad=MAX_RUDDER,
                max_speed_mps=MAX_SPEED,
                heading_gain_K_u=K_U,
            )
            for i, s in enumerate(starts)
        ]
        w = World(vs, obj, contact_distance_m=CONTACT_M)
        n = len(vs)
        st = start_engagement(
            cfg,
            starts,
            targets,
            hull.vertices_m,
            np.full(n, MAX_SPEED),
            np.full(n, rmin),
            np.full(n, K_U),
        )
        latch_t = np.full(n, np.nan)
        n_ctrl = int(round(TIME_LIMIT_S / CONTROL_DT))
        for k in range(n_ctrl + 1):
            t = k * CONTROL_DT
            poses = np.array([w.vessel_pose(i) for i in range(n)])
            lat = np.array([w.is_latched(i) for i in range(n)])
            v, ready, st = engagement_step(st, t, poses, lat, hull.vertices_m, targets)
            for i in np.nonzero(ready & ~lat)[0]:
                if w.try_latch(int(i))[0]:
                    latch_t[i] = t
            for i in range(n):
                if not w.is_latched(i):
                    w.set_velocity_setpoint(i, v[i])
            if all(w.is_latched(i) for i in range(n)) or k == n_ctrl:
                break
            for _ in range(int(round(CONTROL_DT / WORLD_DT))):
                w.step(WORLD_DT)
        out.append(
            {
                "latch_t": latch_t,
                "max_intrusion_m": w.stats.max_hull_intrusion_m,
                "contact_events": w.stats.contact_events,
                "new_passes": _new_passes(st),
            }
        )
        if progress:
            print(f"  [{method}/world] trial {count + 1}/{len(trials)}", file=sys.stderr)
    return out


def _worker(args) -> list[dict]:
    trials, method, engine, progress = args
    sim = _simulate_batch if engine == "batch" else _simulate_world
    return sim(trials, method, progress)


def run(
    trials: int = 200,
    seed: int = 0,
    method: str = "docking",
    *,
    jobs: int = 1,
    engine: str = "batch",
    progress: bool = False,
) -> dict:
    """Run ``trials`` trials of one method; returns the summary (and per-trial results).

    Keys: method, trials, vessels, latched, latch_rate, trials_all_latched,
    trials_with_intrusion, max_intrusion_m, contact_events, new_passes, median_latch_s,
    p90_latch_s, median_ratio, p90_ratio, wall_s, per_trial (latch_t, bound_s, ... per trial).
    The ratio is latch time / Dubins bound (shortest Dubins path at the minimum turn radius
    from the start pose to the attachment pose with its final heading, over max speed).
    """
    t0 = time.time()
    cases = make_trials(trials, seed)
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    if jobs > 1 and trials > 1:
        chunks = [cases[j::jobs] for j in range(jobs)]
        ctx = multiprocessing.get_context("fork" if sys.platform != "win32" else "spawn")
        with ctx.Pool(jobs) as pool:
            parts = pool.map(
                _worker, [(c, method, engine, progress and j == 0) for j, c in enumerate(chunks)]
            )
        results: list[dict] = [None] * trials  # type: ignore[list-item]
        for j, part in enumerate(parts):
            for m, r in enumerate(part):
                results[j + m * jobs] = r
    else:
        results = _worker((cases, method, engine, progress))
    lt, ratio = [], []
    for (starts, targets), r in zip(cases, results, strict=True):
        bound = np.array(
            [dubins_length_m(s, t, rmin) / MAX_SPEED for s, t in zip(starts, targets, strict=True)]
        )
        r["bound_s"] = bound
        ok = ~np.isnan(r["latch_t"])
        lt.extend(r["latch_t"][ok])
        ratio.extend(r["latch_t"][ok] / bound[ok])
    n_v = trials * N_VESSELS

    def pct(a, q):
        return float(np.percentile(a, q)) if len(a) else math.nan

    return {
        "method": method,
        "trials": trials,
        "vessels": n_v,
        "latched": len(lt),
        "latch_rate": len(lt) / n_v if n_v else math.nan,
        "trials_all_latched": sum(bool(np.all(~np.isnan(r["latch_t"]))) for r in results),
        "trials_with_intrusion": sum(r["max_intrusion_m"] > 0 for r in results),
        "max_intrusion_m": max((r["max_intrusion_m"] for r in results), default=0.0),
        "contact_events": sum(r["contact_events"] for r in results),
        "new_passes": sum(r["new_passes"] for r in results),
        "median_latch_s": pct(lt, 50),
        "p90_latch_s": pct(lt, 90),
        "median_ratio": pct(ratio, 50),
        "p90_ratio": pct(ratio, 90),
        "wall_s": time.time() - t0,
        "per_trial": results,
    }


def markdown_table(rows: list[dict]) -> str:
    head = (
        "| method | latch rate | trials all latched | trials w/ intrusion | max intrusion (m) "
        "| contact events | median latch (s) | p90 latch (s) | median t/Dubins | p90 t/Dubins "
        "| new passes |"
    )
    sep = "|" + "---|" * 11
    lines = [head, sep]
    for r in rows:
        lines.append(
            f"| {r['method']} | {100 * r['latch_rate']:.1f}% ({r['latched']}/{r['vessels']}) "
            f"| {r['trials_all_latched']}/{r['trials']} | {r['trials_with_intrusion']} "
            f"| {r['max_intrusion_m']:.3f} | {r['contact_events']} | {r['median_latch_s']:.2f} "
            f"| {r['p90_latch_s']:.2f} | {r['median_ratio']:.3f} | {r['p90_ratio']:.3f} "
            f"| {r['new_passes']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--engine", choices=("batch", "world"), default="batch")
    ap.add_argument("--methods", default="paper,docking")
    a = ap.parse_args(argv)
    rows = []
    for method in a.methods.split(","):
        print(f"{method}: {a.trials} trials ...", file=sys.stderr)
        r = run(a.trials, a.seed, method, jobs=a.jobs, engine=a.engine, progress=True)
        print(f"{method}: done in {r['wall_s']:.1f} s", file=sys.stderr)
        rows.append(r)
    print(
        f"{a.trials} trials, seed {a.seed}, {N_VESSELS} vessels, {MAX_SPEED} m/s, time limit "
        f"{TIME_LIMIT_S:.0f} s, world dt {WORLD_DT} s, control {CONTROL_DT} s\n"
    )
    print(markdown_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
