"""Benchmark of the engagement methods ("paper" eq. 6, "docking") in closed loop.

Each trial: the paper's 3 m x 2 m object at the origin, 4 vessels starting 5-30 m from its
centre (outside the hull, >= 2 m apart, random headings, 2 m/s limit, L = 0.5 m, rudder
pi/4, K_u = 1), and either random valid targets (points on the hull >= 0.5 m apart, thrust
within +-60 deg of the face's inward normal, and a ranking exists in which no latched vessel
sits on a later vessel's approach line) or, every 4th trial, the paper's four fixed targets.
The engagement controller runs every 0.05 s, the vessels are stepped with dt = 0.01 s by
eqs. (1)-(2); a vessel flagged ``ready_to_latch`` requests a latch (the World's rule),
re-sent every 0.5 s while flagged, as the mission does.

Between the worlds and the controllers sits a link (:class:`LinkModel`, as
``gcs.transport_inproc.InProcessTransport`` does it): commands and telemetry delayed by a
latency each way, and optionally MAVLink-like telemetry (1e-7 deg position grid for the
vessels and the object, centidegree headings, the simulator's 20 Hz 40/60 ms telemetry
schedule) and ground-station timing (late ticks, computing time, long planning ticks) as
over MAVLink with the simulator sped up ten times. The default run has the zero-latency
rows of both methods, then "docking" at 0.1 and 0.25 s each way, plain and MAVLink-like.
Latch times are when the latch happens in the world.

Two engines: ``batch`` (default) steps all trials at once with a vectorised replica of
``vehicle_sim.world.World`` for free vessels next to a static object (latched vessels do not
thrust during engagement, so the object never moves); ``world`` uses one ``World`` per
trial (slow; the smoke test checks that both agree).

Usage: ``python bench/bench_engagement.py [--trials N] [--latency-trials M]
[--latencies 0.1,0.25,0.1m,0.25m] [--seed S] [--jobs J] [--engine E] [--methods M]``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from controllers.angles import wrap_angle_rad  # noqa: E402
from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD  # noqa: E402
from controllers.dubins import dubins_length_m  # noqa: E402
from controllers.engagement import (  # noqa: E402
    EngagementConfig,
    engagement_step,
    start_engagement,
)
from controllers.hull import ConvexHull  # noqa: E402
from controllers.kinematics import (  # noqa: E402
    advance_vessel_poses,
    min_turn_radius_m,
    track_velocities,
    vessel_turn_rates_radps,
)

N_VESSELS = 4
MAX_SPEED = 2.0
LENGTH_L = 0.5
MAX_RUDDER = math.pi / 4
K_U = 1.0
WORLD_DT = 0.01
CONTROL_DT = 0.05
TIME_LIMIT_S = 60.0
CAPTURE_M = 0.2
CONE_RAD = DEFAULT_ACHIEVABLE_CONE_RAD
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


class BatchWorld:
    """``World`` for B trials x n free vessels around a static object at the origin.

    Same arithmetic as ``World.step`` (eq. 2 tracker, exact eq. 1 arc, wrap: the vectorised
    ``controllers.kinematics`` functions), ``try_latch``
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
        speed, rud = track_velocities(self.setpoint, self.pose[..., 2], heading_gain_K_u=K_U,
                                      length_L_m=LENGTH_L, max_speed_mps=MAX_SPEED,
                                      max_rudder_rad=MAX_RUDDER)
        self.speed = np.where(free, speed, self.speed)
        self.rudder = np.where(free, rud, self.rudder)
        rate = vessel_turn_rates_radps(self.speed, self.rudder, LENGTH_L)
        moved = advance_vessel_poses(self.pose, self.speed, rate, dt)
        self.pose = np.where(free[..., None], moved, self.pose)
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


# --------------------------------------------------------------------------------------
# the link between the worlds and their ground stations
# --------------------------------------------------------------------------------------

# GLOBAL_POSITION_INT carries lat/lon in 1e-7 deg: ~1.11 cm north, ~0.87 cm east at the
# paper config's origin (38.98 deg N); the heading in centidegrees (ATTITUDE yaw is a float)
QUANT_NORTH_M = 1e-7 * math.pi / 180.0 * 6378137.0
QUANT_EAST_M = QUANT_NORTH_M * math.cos(math.radians(38.9786))
QUANT_HEADING_RAD = math.radians(0.01)


class LinkSpec(NamedTuple):
    """One benchmark row's link: latencies each way, and whether telemetry looks like
    MAVLink's (``mavlink``: positions on the 1e-7 deg grid with a random grid phase, the
    object's position too, headings in centidegrees, telemetry sampled on the simulator's
    20 Hz schedule of 40/60 ms gaps at a random phase, and the ground station's ticks and
    computing time jittered as at speedup 10: see :func:`_drive`)."""

    command_latency_s: float = 0.0
    telemetry_latency_s: float = 0.0
    mavlink: bool = False

    def label(self) -> str:
        base = f"{self.command_latency_s:g} / {self.telemetry_latency_s:g}"
        return base + (" + MAVLink-like" if self.mavlink else "")


class LinkModel:
    """Delays (and optionally quantises) what B worlds and their controllers exchange.

    Mirrors :class:`gcs.transport_inproc.InProcessTransport`: an observation at control time
    t is the newest telemetry sample taken at or before ``t - telemetry_latency_s`` (samples
    at the control ticks, or on the MAVLink-like schedule); a command sent at t takes effect
    at the first world step at or after ``t + command_latency_s`` (+ jitter, order kept).
    Random draws come from one generator per trial, so both engines see the same link.
    """

    def __init__(self, spec: LinkSpec, n_trials: int, rngs: list[np.random.Generator]) -> None:
        self.spec = spec
        self.rngs = rngs
        b = n_trials
        self.samples: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # world step -> state
        self.pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.last_due = np.full(b, -math.inf)
        if spec.mavlink:
            self.phase_steps = np.array([int(r.integers(0, 10)) for r in rngs])
            self.grid = np.array([r.uniform(0.0, 1.0, 2) for r in rngs])  # (B, 2) phase
            self.hull_offset = np.array(
                [r.uniform(-0.5, 0.5, 2) for r in rngs]
            ) * np.array([QUANT_EAST_M, QUANT_NORTH_M])
        else:
            self.phase_steps = np.zeros(b, int)
            self.grid = np.zeros((b, 2))
            self.hull_offset = np.zeros((b, 2))

    @staticmethod
    def _step(t: float) -> int:
        return int(round(t / WORLD_DT))

    def record(self, t: float, pose: np.ndarray, latched: np.ndarray) -> None:
        """The true state after the world step that ends at t."""
        k = self._step(t)
        self.samples[k] = (pose.copy(), latched.copy())
        keep = self._step(self.spec.telemetry_latency_s + 0.5)
        for old in [j for j in self.samples if j < k - keep]:
            del self.samples[old]

    def _sample_step(self, t: float) -> np.ndarray:
        """Per trial, the world step of the sample an observation at t shows."""
        latest = int(math.floor((t - self.spec.telemetry_latency_s) / WORLD_DT + 1e-6))
        if not self.spec.mavlink:
            tick = int(round(CONTROL_DT / WORLD_DT))
            return np.full(len(self.rngs), max(0, latest - latest % tick))
        out = np.zeros(len(self.rngs), int)
        for b, ph in enumerate(self.phase_steps):
            j = latest
            while j > 0 and (j - ph) % 10 not in (0, 4):
                j -= 1
            out[b] = max(0, j)
        return out

    def observe(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        steps = self._sample_step(t)
        first = min(self.samples)
        poses, latched = [], []
        for b, k in enumerate(steps):
            p, lat = self.samples[max(first, int(k))]
            poses.append(p[b])
            latched.append(lat[b])
        pose = np.array(poses)
        if self.spec.mavlink:
            q = np.array([QUANT_EAST_M, QUANT_NORTH_M])
            g = self.grid[:, None, :] * q
            pose[..., :2] = np.round((pose[..., :2] - g) / q) * q + g
            pose[..., 2] = np.round(pose[..., 2] / QUANT_HEADING_RAD) * QUANT_HEADING_RAD
        return pose, np.array(latched)

    def send(
        self, t: float, setpoints: np.ndarray, grabs: np.ndarray, sent: np.ndarray,
        busy_s: np.ndarray | None = None,
    ) -> None:
        """Commands of the trials in ``sent`` (B,), computed from what was seen at t, leave
        ``busy_s`` (B,) later."""
        due = np.full(len(self.rngs), t + self.spec.command_latency_s)
        if busy_s is not None:
            due = due + busy_s
        due = np.maximum(due, self.last_due)  # no overtaking
        self.last_due = np.where(sent, due, self.last_due)
        due = np.where(sent, due, math.inf)
        self.pending.append((due, setpoints.copy(), grabs & sent[:, None]))

    def deliver(self, t: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(trials it reaches (B,), setpoints, grabs) of what reaches the worlds at t."""
        out, keep = [], []
        for due, sp, gr in self.pending:
            now = due <= t + 1e-9
            if now.any():
                out.append((now, sp, gr & now[:, None]))
            if not now.all():
                keep.append((np.where(now, math.inf, due), sp, gr))
        self.pending = [p for p in keep if np.isfinite(p[0]).any()]
        return out


# --------------------------------------------------------------------------------------
# engines
# --------------------------------------------------------------------------------------


def _trial_rngs(seed: int, ids: list[int]) -> list[np.random.Generator]:
    return [np.random.default_rng([seed, k, 1729]) for k in ids]


def _mavlink_like_schedule(
    r: np.random.Generator, first: bool, replanned: bool, every: int, step: int, deadline: int,
) -> tuple[float, int, int]:
    """(computing time s, step of the next tick, new nominal deadline) of a trial's tick
    over MAVLink: a step or two of computing, longer on the first tick (planning) and on
    one that starts a new pass (planning again); now and then a few steps late, the
    deadline then moved so that the debt is dropped."""
    steps = int(r.integers(0, 3))
    if first:
        steps = int(r.integers(50, 150))  # planning
    elif replanned:
        steps = int(r.integers(20, 60))  # a new pass: planning again
    busy_s = steps * WORLD_DT
    late = int(r.integers(1, 6)) if r.random() < 0.12 else 0
    deadline += every
    next_tick = max(deadline + late, step + steps + 1)
    deadline = max(deadline, next_tick - every)  # drop the debt
    return busy_s, next_tick, deadline


def _drive(
    cases, ids, method: str, link_spec: LinkSpec, seed: int, world, progress: bool,
    overrides: dict | None = None,
) -> list[dict]:
    """The closed loop shared by both engines; ``world`` is a BatchWorld or a _WorldBatch.

    Time runs in world steps. Each trial's ground station ticks every control period
    (MAVLink-like: sometimes a few steps late, catching up after, as the runner's deadline
    clock does when the host is busy); what a tick sends leaves after its computing time
    (MAVLink-like: a step or two; the first tick, which plans, and any tick that replans,
    take longer, as they do over MAVLink with a simulator sped up ten times) and crosses
    the link (:class:`LinkModel`)."""
    hull = paper_hull()
    cfg = EngagementConfig(method=method, **(overrides or {}))
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    bsz, n = len(cases), N_VESSELS
    speeds, radii, gains = np.full(n, MAX_SPEED), np.full(n, rmin), np.full(n, K_U)
    rngs = _trial_rngs(seed, ids)
    link = LinkModel(link_spec, bsz, rngs)
    hulls = [hull.vertices_m + link.hull_offset[b] for b in range(bsz)]
    link.record(0.0, world.poses(), world.latched_now())
    states = [None] * bsz
    latch_t = np.full((bsz, n), np.nan)
    last_grab = np.full((bsz, n), -math.inf)
    active = np.ones(bsz, bool)
    every = int(round(CONTROL_DT / WORLD_DT))
    n_steps = int(round(TIME_LIMIT_S / WORLD_DT))
    deadline = np.zeros(bsz, int)  # step of each trial's next nominal tick
    next_tick = np.zeros(bsz, int)
    jitter = link_spec.mavlink

    def deliver(ts: float) -> None:
        for reach, sp, gr in link.deliver(ts):
            for b, i in zip(*np.nonzero(gr), strict=True):
                if world.try_latch(int(b), int(i)) and np.isnan(latch_t[b, i]):
                    latch_t[b, i] = ts
            world.set_setpoints(reach, sp)

    for step in range(n_steps + 1):
        ts = step * WORLD_DT
        deliver(ts)
        due = active & (next_tick == step)
        if due.any():
            obs_pose, obs_lat = link.observe(ts)
            cmds = np.zeros((bsz, n, 2))
            grabs = np.zeros((bsz, n), bool)
            busy = np.zeros(bsz)
            for b in np.nonzero(due)[0]:
                first = states[b] is None
                if first:
                    states[b] = start_engagement(
                        cfg, obs_pose[b], cases[b][1], hulls[b], speeds, radii, gains
                    )
                passes = states[b].passes
                v, ready, states[b] = engagement_step(
                    states[b], ts, obs_pose[b], obs_lat[b], hulls[b], cases[b][1]
                )
                cmds[b] = np.where(obs_lat[b][:, None], 0.0, v)
                want = ready & ~obs_lat[b] & (ts - last_grab[b] >= 0.5 - 1e-9)  # mission retry
                last_grab[b, want] = ts
                grabs[b] = want
                if jitter:
                    busy[b], next_tick[b], deadline[b] = _mavlink_like_schedule(
                        rngs[b], first, states[b].passes != passes, every, step, deadline[b])
                else:
                    deadline[b] += every
                    next_tick[b] = deadline[b]
            link.send(ts, cmds, grabs, due, busy)
            deliver(ts)  # zero latency: before the world steps on
        active &= ~world.latched_now().all(axis=1)
        if not active.any() or step == n_steps:
            break
        world.step(WORLD_DT, active)
        link.record(ts + WORLD_DT, world.poses(), world.latched_now())
        if progress and step % 2000 == 0:
            print(f"  [{method}] t={ts:5.1f} s, {int(active.sum())} trials running",
                  file=sys.stderr)
    return _trial_results(world, latch_t, states)


def _trial_results(world, latch_t: np.ndarray, states: list) -> list[dict]:
    """Each trial's outcome: latch times, worst hull intrusion, contacts, new passes."""
    return [
        {
            "latch_t": latch_t[b],
            "max_intrusion_m": world.intrusion_of(b),
            "contact_events": world.contacts_of(b),
            "new_passes": _new_passes(states[b]) if states[b] is not None else 0,
        }
        for b in range(len(states))
    ]


class _BatchEngine(BatchWorld):
    """BatchWorld with the interface :func:`_drive` uses."""

    def poses(self) -> np.ndarray:
        return self.pose

    def latched_now(self) -> np.ndarray:
        return self.latched

    def set_setpoints(self, reach: np.ndarray, setpoints: np.ndarray) -> None:
        sel = reach[:, None] & ~self.latched
        self.setpoint = np.where(sel[..., None], setpoints, self.setpoint)

    def intrusion_of(self, b: int) -> float:
        return float(self.max_intrusion[b])

    def contacts_of(self, b: int) -> int:
        return int(self.contacts[b])


class _WorldBatch:
    """One ``vehicle_sim.world.World`` per trial behind the same interface (slow, exact)."""

    def __init__(self, starts: np.ndarray) -> None:
        from vehicle_sim.world import ObjectSpec, VesselSpec, World

        hull = paper_hull()
        self.worlds = []
        for s in starts:
            obj = ObjectSpec(hull, 1000.0, 1083.0, 0.25, 0.25)
            vs = [
                VesselSpec(
                    f"v{i}", p, 500.0, 300.0, length_L_m=LENGTH_L, max_rudder_rad=MAX_RUDDER,
                    max_speed_mps=MAX_SPEED, heading_gain_K_u=K_U,
                )
                for i, p in enumerate(s)
            ]
            self.worlds.append(World(vs, obj, contact_distance_m=CONTACT_M))

    def poses(self) -> np.ndarray:
        return np.array([[w.vessel_pose(i) for i in range(w.vessel_count)] for w in self.worlds])

    def latched_now(self) -> np.ndarray:
        return np.array([[w.is_latched(i) for i in range(w.vessel_count)] for w in self.worlds])

    def try_latch(self, b: int, i: int) -> bool:
        return bool(self.worlds[b].try_latch(i)[0])

    def set_setpoints(self, reach: np.ndarray, setpoints: np.ndarray) -> None:
        for b in np.nonzero(reach)[0]:
            w = self.worlds[b]
            for i in range(w.vessel_count):
                if not w.is_latched(i):
                    w.set_velocity_setpoint(i, setpoints[b, i])

    def step(self, dt: float, active: np.ndarray) -> None:
        for b in np.nonzero(active)[0]:
            self.worlds[b].step(dt)

    def intrusion_of(self, b: int) -> float:
        return float(self.worlds[b].stats.max_hull_intrusion_m)

    def contacts_of(self, b: int) -> int:
        return int(self.worlds[b].stats.contact_events)


def _worker(args) -> list[dict]:
    cases, ids, method, engine, link_spec, seed, progress, overrides = args
    starts = np.array([s for s, _ in cases])
    world = _BatchEngine(starts, paper_hull()) if engine == "batch" else _WorldBatch(starts)
    return _drive(cases, ids, method, link_spec, seed, world, progress, overrides)


def run(
    trials: int = 200,
    seed: int = 0,
    method: str = "docking",
    *,
    jobs: int = 1,
    engine: str = "batch",
    progress: bool = False,
    command_latency_s: float = 0.0,
    telemetry_latency_s: float = 0.0,
    mavlink_like: bool = False,
    overrides: dict | None = None,
) -> dict:
    """Run ``trials`` trials of one method over one link; returns the summary (and per-trial
    results).

    Keys: method, link, trials, vessels, latched, latch_rate, trials_all_latched,
    trials_with_intrusion, max_intrusion_m, contact_events, new_passes, median_latch_s,
    p90_latch_s, median_ratio, p90_ratio, wall_s, per_trial (latch_t, bound_s, ... per trial).
    The ratio is latch time / Dubins bound (shortest Dubins path at the minimum turn radius
    from the start pose to the attachment pose with its final heading, over max speed); the
    latch time is when the latch happens in the world (the grab has crossed the link).
    ``overrides``: EngagementConfig fields to change (e.g. ``{"latency_s": 0.2}``).
    """
    t0 = time.time()
    spec = LinkSpec(command_latency_s, telemetry_latency_s, mavlink_like)
    cases = make_trials(trials, seed)
    rmin = min_turn_radius_m(LENGTH_L, MAX_RUDDER)
    ids = list(range(trials))
    if jobs > 1 and trials > 1:
        chunks = [(cases[j::jobs], ids[j::jobs]) for j in range(jobs)]
        ctx = multiprocessing.get_context("fork" if sys.platform != "win32" else "spawn")
        with ctx.Pool(jobs) as pool:
            parts = pool.map(
                _worker,
                [
                    (c, i, method, engine, spec, seed, progress and j == 0, overrides)
                    for j, (c, i) in enumerate(chunks)
                ],
            )
        results: list[dict] = [None] * trials  # type: ignore[list-item]
        for j, part in enumerate(parts):
            for m, r in enumerate(part):
                results[j + m * jobs] = r
    else:
        results = _worker((cases, ids, method, engine, spec, seed, progress, overrides))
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
        "link": spec.label(),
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
        "| method | latency cmd / tel (s) | latch rate | trials all latched "
        "| trials w/ intrusion | max intrusion (m) | contact events | median latch (s) "
        "| p90 latch (s) | median t/Dubins | p90 t/Dubins | new passes |"
    )
    sep = "|" + "---|" * 12
    lines = [head, sep]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r.get('link', '0 / 0')} "
            f"| {100 * r['latch_rate']:.1f}% ({r['latched']}/{r['vessels']}) "
            f"| {r['trials_all_latched']}/{r['trials']} | {r['trials_with_intrusion']} "
            f"| {r['max_intrusion_m']:.3f} | {r['contact_events']} | {r['median_latch_s']:.2f} "
            f"| {r['p90_latch_s']:.2f} | {r['median_ratio']:.3f} | {r['p90_ratio']:.3f} "
            f"| {r['new_passes']} |"
        )
    return "\n".join(lines)


def _parse_latencies(text: str) -> list[LinkSpec]:
    """``"0,0.1,0.25,0.1m"``: each way that many seconds; a trailing ``m`` adds the
    MAVLink-like telemetry (quantisation, 20 Hz 40/60 ms schedule, command jitter)."""
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        mav = item.endswith("m")
        lat = float(item[:-1] if mav else item)
        out.append(LinkSpec(lat, lat, mav))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="trials of the zero-latency rows")
    ap.add_argument("--latency-trials", type=int, default=100,
                    help="trials of each docking row with latency")
    ap.add_argument("--latencies", default="0.1,0.25,0.1m,0.25m",
                    help="docking rows with this latency each way (s); 'm': MAVLink-like")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--engine", choices=("batch", "world"), default="batch")
    ap.add_argument("--methods", default="paper,docking")
    a = ap.parse_args(argv)
    plan = [(m, LinkSpec(), a.trials) for m in a.methods.split(",")]
    if "docking" in a.methods.split(","):
        plan += [("docking", spec, a.latency_trials) for spec in _parse_latencies(a.latencies)
                 if spec != LinkSpec()]
    rows = []
    for method, spec, trials in plan:
        print(f"{method} [{spec.label()}]: {trials} trials ...", file=sys.stderr)
        r = run(trials, a.seed, method, jobs=a.jobs, engine=a.engine, progress=True,
                command_latency_s=spec.command_latency_s,
                telemetry_latency_s=spec.telemetry_latency_s, mavlink_like=spec.mavlink)
        print(f"{method}: done in {r['wall_s']:.1f} s", file=sys.stderr)
        rows.append(r)
    print(
        f"seed {a.seed}, {N_VESSELS} vessels, {MAX_SPEED} m/s, time limit "
        f"{TIME_LIMIT_S:.0f} s, world dt {WORLD_DT} s, control {CONTROL_DT} s; latency = "
        "command / telemetry, each way\n"
    )
    print(markdown_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
