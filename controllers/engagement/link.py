"""Link latency: what was sent, what was seen, and the online round-trip estimate
("Link latency" in :mod:`controllers.engagement`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.engagement.config import EngagementConfig


def latency_candidates_s(config: EngagementConfig) -> np.ndarray:
    """The grid of round-trip latencies the online estimate chooses from.

    >>> c = latency_candidates_s(EngagementConfig())
    >>> len(c), float(c[0]), round(float(c[-1]), 6)
    (101, 0.0, 1.0)
    """
    k = max(1, int(round(config.latency_max_s / config.latency_resolution_s)))
    return np.arange(k + 1) * (config.latency_max_s / k)


@dataclass(frozen=True, eq=False)
class LinkHistory:
    """What "docking" remembers of the link (opaque to the mission).

    The velocity commands it returned (it assumes the mission sent them: zero for latched
    vessels), recent poses it was given with the time each was first seen (a pose identical
    to the one before, heading included, is a repeat of an old sample rather than a vessel
    that stopped dead: telemetry at the control rate beats against it, and a repeated sample
    is one period older than a fresh one; at rest the two readings agree anyway), and the
    online latency estimate with its evidence:
    ``cost[c]`` is the (forgetting) sum of squared differences between the displacement seen
    over a short window and the displacement the commands would have produced had the
    round trip been ``latency_candidates_s()[c]``. Arrays are replaced, never modified in
    place, so an old :class:`EngagementState` stays valid.
    """

    cmd_t: np.ndarray  # (K,) when the commands took effect, as far as can be told
    cmd_v: np.ndarray  # (K, n, 2) world m/s
    tick_t: np.ndarray  # (M,) times of the steps that saw the poses below
    obs_t: np.ndarray  # (M, n) when each pose was first seen (repeats keep the first time)
    obs_pose: np.ndarray  # (M, n, 3)
    obs_free: np.ndarray  # (M, n) bool
    cost: np.ndarray  # (C,)
    latency_s: float = 0.0
    sent: int = 0  # commands recorded so far
    gaps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # recent step intervals
    timing_error_s: float = 0.0  # fading maximum of the latency estimate's recent error

    def run_on_s(self, config: EngagementConfig) -> float:
        """How long past one period a command may stay in force: the latency allowance,
        plus how late recent steps came, plus (a multiple of) how far off the latency
        estimate has recently been. The last two are nil in simulation time and tenths of a
        second over a busy MAVLink link with a sped-up simulator."""
        late = float(self.gaps.max()) - config.control_period_s if len(self.gaps) else 0.0
        return (
            config.latency_uncertainty_s
            + max(0.0, late)
            + config.timing_error_gain * self.timing_error_s
        )

    @staticmethod
    def empty(n: int, config: EngagementConfig) -> LinkHistory:
        c = len(latency_candidates_s(config))
        return LinkHistory(
            np.zeros(0), np.zeros((0, n, 2)), np.zeros(0), np.zeros((0, n)), np.zeros((0, n, 3)),
            np.zeros((0, n), bool), np.zeros(c), 0.0,
        )

    def observed(
        self,
        time_s: float,
        poses: np.ndarray,
        free: np.ndarray,
        config: EngagementConfig,
        pose_times_s: np.ndarray | None = None,
    ) -> LinkHistory:
        """With one more observation (keeps what the estimator's window needs).

        ``pose_times_s`` (mission clock), when the transport knows when each pose was
        measured, replaces the guess from repeated poses.

        A step that comes more than a period after the last command means that command left
        late (the ground station was busy, e.g. planning: with a simulator running faster
        than real time a few milliseconds of computing are tenths of a second of its time):
        it is taken as sent one period before this step, as an on-time command would be."""
        keep = max(1, int(round(config.latency_window_s / config.control_period_s)))
        first = max(0, len(self.obs_t) - keep)  # keep + 1 observations with the new one
        seen = np.full(len(poses), float(time_s))
        if pose_times_s is not None:
            seen = np.minimum(np.asarray(pose_times_s, float).reshape(-1), float(time_s))
        elif len(self.obs_t):
            same = np.all(poses == self.obs_pose[-1], axis=1)
            oldest = float(time_s) - config.repeat_age_max_s
            seen = np.where(same, np.maximum(self.obs_t[-1], oldest), seen)
        gaps = self.gaps
        if len(self.tick_t):
            gap = float(time_s) - float(self.tick_t[-1])
            if gap <= config.late_step_ignore_s:
                gaps = np.append(gaps[-config.late_step_memory + 1 :], gap)
        cmd_t = self.cmd_t
        if len(cmd_t) and float(time_s) - float(cmd_t[-1]) > config.control_period_s:
            cmd_t = cmd_t.copy()
            cmd_t[-1] = max(float(time_s) - config.control_period_s, float(cmd_t[-2:-1].max(
                initial=-math.inf)))
        return dataclasses.replace(
            self,
            gaps=gaps,
            cmd_t=cmd_t,
            tick_t=np.append(self.tick_t[first:], float(time_s)),
            obs_t=np.concatenate([self.obs_t[first:], seen[None]]),
            obs_pose=np.concatenate([self.obs_pose[first:], np.asarray(poses, float)[None]]),
            obs_free=np.concatenate([self.obs_free[first:], free[None]]),
        )

    def commanded(
        self, time_s: float, velocities: np.ndarray, config: EngagementConfig
    ) -> LinkHistory:
        """With one more command; drops commands older than any latency still considered
        (keeping the one in force at the cut, so the command signal stays exact there)."""
        cut = time_s - (
            max(config.latency_max_s, self.latency_s) + config.latency_window_s
            + config.repeat_age_max_s + 3.0 * config.control_period_s
        )
        first = max(0, int(np.searchsorted(self.cmd_t, cut, side="right")) - 1)
        return dataclasses.replace(
            self,
            sent=self.sent + 1,
            cmd_t=np.append(self.cmd_t[first:], time_s),
            cmd_v=np.concatenate([self.cmd_v[first:], np.asarray(velocities, float)[None]]),
        )


def _commanded_distance(
    cmd_t: np.ndarray, speeds: np.ndarray, query: np.ndarray, rows: np.ndarray | None = None
) -> np.ndarray:
    """Distance commanded between the first kept command and each query time, per vessel
    (speed held between commands, zero before the first): ``query`` (n, q) per vessel (or
    (q,) shared; or (u, q) distinct rows with ``rows`` (n,) the row of each vessel),
    ``speeds`` (K, n); returns ``(n, q)``. The knots are shared, so this is ``np.interp``
    for every vessel at once (same bracket, same formula; the bracket found once per
    distinct row).

    >>> _commanded_distance(np.array([0.0, 1.0]), np.array([[1.0], [2.0]]),
    ...                     np.array([-1.0, 0.5, 1.0, 2.0])).tolist()
    [[0.0, 0.5, 1.0, 3.0]]
    >>> _commanded_distance(np.array([0.0, 1.0]), np.array([[1.0, 2.0], [2.0, 2.0]]),
    ...                     np.array([[0.5, 2.0]]), np.array([0, 0])).tolist()
    [[0.5, 3.0], [1.0, 4.0]]
    """
    n = speeds.shape[1]
    dt = np.diff(cmd_t)
    cum = np.vstack([np.zeros((1, n)), np.cumsum(speeds[:-1] * dt[:, None], 0)])
    far = 1e3
    knots = np.append(cmd_t, cmd_t[-1] + far)
    cum = np.vstack([cum, cum[-1] + speeds[-1] * far]).T  # (n, K + 1)
    q = np.asarray(query, float)
    if rows is None:  # a row per vessel: no gathers by row (the same values)
        q = np.broadcast_to(q, (n, q.shape[-1]))
    last = len(knots) - 1
    j = np.searchsorted(knots, q, side="right") - 1  # the last knot at or before
    jc = np.clip(j, 0, max(0, last - 1))
    jc1 = np.minimum(jc + 1, last)
    xj, xj1 = knots[jc], knots[jc1]
    if len(q) == 1:  # one row for all: columns of cum
        fj, fj1 = np.take(cum, jc[0], axis=1), np.take(cum, jc1[0], axis=1)
    else:  # each vessel's row of cum at its row's knots (a flat gather; jc1 = jc + 1)
        at = (jc if rows is None else jc[rows]) + (np.arange(n) * cum.shape[1])[:, None]
        flat = cum.ravel()
        fj, fj1 = flat[at], flat[at + 1]
    if rows is None or len(q) == 1:  # (one row: it broadcasts over the vessels)
        return _interpolated(q, j, xj, xj1, fj, fj1, cum, last)
    return _interpolated(q[rows], j[rows], xj[rows], xj1[rows], fj, fj1, cum, last)


def _interpolated(q: np.ndarray, j: np.ndarray, xj: np.ndarray, xj1: np.ndarray,
                  fj: np.ndarray, fj1: np.ndarray, cum: np.ndarray, last: int) -> np.ndarray:
    """``np.interp``'s formula between the knots ``xj``, ``xj1`` (values ``fj``, ``fj1``;
    ``j`` the knot at or before each query ``q``, -1 before the first), the ends of
    ``cum`` held outside them."""
    with np.errstate(divide="ignore", invalid="ignore"):  # (in place: the same operations)
        mid = np.subtract(fj1, fj)
        mid /= np.subtract(xj1, xj)
        mid *= np.subtract(q, xj)
        mid += fj
    out = np.where(xj == q, fj, mid)
    before, after = j < 0, j >= last  # (rare: the window reaches past the kept commands)
    if before.any():
        out = np.where(before, cum[:, :1], out)
    if after.any():
        out = np.where(after, cum[:, last:], out)
    return out


def update_latency_estimate(
    link: LinkHistory, config: EngagementConfig, max_speed_mps: np.ndarray
) -> LinkHistory:
    """One step of the online round-trip latency estimate (after the newest observation).

    Under eq. (2) the applied speed is ``min(|v_d|, max_speed)`` at once (NOTES P3), so the
    distance a vessel covers over a window is the integral of its commanded speed over the
    same window moved back by the round trip. For each candidate latency, the difference
    between the displacement seen over the last ``latency_window_s`` and that integral is
    added to its evidence through a robust loss (``c^2 log(1 + r^2 / c^2)``, c =
    ``latency_loss_scale_m``: a rare odd window does not outvote the rest; old evidence
    fades over ``latency_memory_s``); the
    estimate is the candidate with the least evidence against it, the smallest one on a tie.
    While a vessel has not moved since its first command, every candidate at least as long
    as the time since is exact, so the estimate is that lower bound; once it moves, the
    onset pins it. Constant speed leaves every candidate equally good (no information), so
    a sluggish clock or a steady speed error does not bias it.

    A vessel sent 2 m/s from t = 0 that is seen to start moving 0.2 s later:

    >>> cfg = EngagementConfig()
    >>> link = LinkHistory.empty(1, cfg)
    >>> for k in range(30):
    ...     t = 0.05 * k
    ...     seen = np.array([[2.0 * max(0.0, t - 0.2), 0.0, 0.0]])
    ...     link = link.observed(t, seen, np.array([True]), cfg)
    ...     link = update_latency_estimate(link, cfg, np.array([2.0]))
    ...     link = link.commanded(t, np.array([[2.0, 0.0]]), cfg)
    >>> link.latency_s, link.sent, round(link.run_on_s(cfg), 6)
    (0.2, 30, 0.05)
    """
    m_obs = len(link.obs_t)
    if m_obs < 2 or len(link.cmd_t) == 0:
        return link
    k = m_obs - 1
    a = 0  # the window: from the oldest kept observation (latency_window_s back)
    free = link.obs_free[a] & link.obs_free[k]
    cand = latency_candidates_s(config)
    step = max(0.0, float(np.max(link.obs_t[k]) - np.max(link.obs_t[k - 1])))
    cost = link.cost * math.exp(-step / config.latency_memory_s)
    idx = np.nonzero(free & (link.obs_t[k] > link.obs_t[a]))[0]
    if len(idx):
        speeds = np.minimum(np.linalg.norm(link.cmd_v[:, idx], axis=2), max_speed_mps[None, idx])
        nc = len(cand)
        t_k, t_a = link.obs_t[k, idx], link.obs_t[a, idx]
        rows = None
        if np.all(t_k == t_k[0]) and np.all(t_a == t_a[0]):  # seen at the same two times:
            t_k, t_a, rows = t_k[:1], t_a[:1], np.zeros(len(idx), int)  # one query row
        q = np.concatenate([t_k[:, None] - cand[None], t_a[:, None] - cand[None]], axis=1)
        dist = _commanded_distance(link.cmd_t, speeds, q, rows)
        d_seen = link.obs_pose[k, idx, :2] - link.obs_pose[a, idx, :2]
        seen = np.hypot(d_seen[:, 0], d_seen[:, 1])[:, None]
        resid = seen - (dist[:, :nc] - dist[:, nc:])
        c2 = config.latency_loss_scale_m**2
        # the evidence added vessel by vessel, in order (a cumulative sum is sequential)
        cost = np.cumsum(np.vstack([cost[None], c2 * np.log1p(resid ** 2 / c2)]),
                         axis=0)[-1]
        span = np.maximum(1e-6, link.obs_t[k, idx] - link.obs_t[a, idx])
    j = int(np.argmin(cost))
    timing = link.timing_error_s * math.exp(-step / config.timing_error_memory_s)
    if len(idx):
        # how far off the chosen latency is now, in seconds (the displacement not explained
        # over the commanded speed): a link that is late now and then (a busy host) leaves
        # the vessels that much further on than predicted
        pred_j = dist[:, j] - dist[:, nc + j]
        speed = np.maximum(config.timing_error_min_speed_mps, pred_j / span)
        timing = max(timing, float(np.max(np.abs(resid[:, j]) / speed)))
    return dataclasses.replace(
        link, cost=cost, latency_s=float(cand[j]), timing_error_s=min(timing, 1.0)
    )
