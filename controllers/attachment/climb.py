"""Eq. (5), sampled: the climb of the capability measure, vectorised over a stack of starts
(the rules are in :mod:`controllers.attachment`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.attachment.boundary import DEFAULT_ACHIEVABLE_CONE_RAD, _Boundary
from controllers.attachment.measure import CapabilityMeasure, _Evaluator
from controllers.attachment.pairs import PairSet, arc_window_m, find_pairs, reach_m
from controllers.attachment.prune import Prune
from controllers.attachment.results import _ClimbStack, _State
from controllers.hull import ConvexHull

_STEP_FLOOR = 1e-10  # backtracking gives up below this step size
_MAX_STEP = 10.0
_STALL_ITERATIONS = 10  # consecutive gains below the tolerance that end a climb
_EARLY_PROBE_STALLS = 3  # ... that make the "transfer" rule try corner transfers
_WINDOW, _WINDOW_GAIN = 100, 1e-4  # a climb also ends if 100 steps raised V < 0.01 %
_TRANSFER_FRACTIONS = 2.0 ** -np.arange(6)  # transfer trial arc lengths / the face's length
_REF_PERIMETER_M = 20.0  # arc steps scale with perimeter / this on hulls larger than it


def arc_step_scale(perimeter_m: float) -> float:
    """The factor on the climb's arc-length steps (issue 12): 1 up to a 20 m perimeter, then
    perimeter / 20 m.

    d log V / ds of one phantom falls as 1 / (hull size), so a step of h * D metres shrank
    with the hull while the phantoms have further to go: on the 60 m x 40 m barge the climb
    sat at the step cap (h = 10) and stopped at its 2000-iteration limit. With the factor a
    step moves a phantom as far in metres as on a 20 m hull (a finer step relative to the
    hull, closer to eq. (5)'s flow than the fully scale-free (size / 20 m)^2, which on random
    large hulls reached lower V more often). The thrust-angle steps, whose gradient does not
    depend on the size, keep h; every hull up to 20 m round (the paper's 3 m x 2 m is 10 m)
    climbs exactly as before.

    >>> arc_step_scale(10.0), arc_step_scale(200.0)
    (1.0, 10.0)
    """
    return max(1.0, float(perimeter_m) / _REF_PERIMETER_M)


@dataclass
class _Rows:
    """The rows of a stacked climb still climbing (kept compact) and their own state."""

    st: _State
    ids: np.ndarray  # output rows of the rows still climbing
    h: np.ndarray  # step sizes
    stalls: np.ndarray  # consecutive gains below the tolerance
    probe: np.ndarray  # this iteration tries corner transfers
    final: np.ndarray  # ... and stops if none raises the measure
    done: np.ndarray
    converged: np.ndarray

    def take(self, keep: np.ndarray) -> _Rows:
        return _Rows(self.st.take(keep), self.ids[keep], self.h[keep], self.stalls[keep],
                     self.probe[keep], self.final[keep], self.done[keep], self.converged[keep])


class _Climber:
    """Eq. (5) sampled, for a stack of starts at once (module docstring for the rules)."""

    def __init__(self, hull: ConvexHull, mass_kg: float, inertia_kg_m2: float,
                 measure: CapabilityMeasure, cone: float, sigma: float, max_iterations: int,
                 initial_step: float, tolerance: float, corner_rule: str):
        self.boundary = _Boundary(hull, cone)
        self.evaluator = _Evaluator(measure, mass_kg, inertia_kg_m2)
        self.sigma = float(sigma)
        self.max_iterations = int(max_iterations)
        self.initial_step = float(initial_step)
        self.tolerance = float(tolerance)
        self.transfer = corner_rule == "transfer"
        self.arc_scale = arc_step_scale(self.boundary.perimeter)
        # pairs closer than sigma lie within this arc gap (None: look at all pairs)
        self.window = (arc_window_m(self.boundary.vertices, reach_m(self.sigma))
                       if self.sigma > 0 else None)

    def climb(self, S0: np.ndarray, TH0: np.ndarray,
              prune: Prune | None = None) -> _ClimbStack:
        """Climb every row of (S0, TH0): feasible arc lengths and thrust angles, (B, n).

        The rows still climbing are kept compact; per iteration each takes at most one
        accepted step (an ordinary step found by backtracking, or a corner transfer).
        ``prune``: the rows :class:`Prune` stops end there (not converged; the many-start
        search's early pruning, issue 12).
        """
        st, out = self._start(S0, TH0)
        B, n = st.s.shape
        rows = _Rows(st, np.arange(B), np.full(B, self.initial_step), np.zeros(B, dtype=int),
                     np.zeros(B, dtype=bool), np.zeros(B, dtype=bool),
                     ~(st.value > 0),  # a degenerate start (V = 0) has no gradient to follow
                     np.zeros(B, dtype=bool))
        sigma_on = self.sigma > 0 and n > 1
        for k in range(1, self.max_iterations + 1):
            if prune is not None and k % prune.every == 0 and rows.ids.size > 1:
                rows.done |= prune.stops(k, rows.st.value, out.history[np.arange(B),
                                                                       out.count - 1].max())
            if rows.done.any():  # retire finished rows, keep the rest compact
                self._retire(out, rows.st, rows.ids, rows.done, rows.converged)
                rows = rows.take(np.flatnonzero(~rows.done))
            if rows.ids.size == 0:
                break
            out.iterations[rows.ids] = k
            old_value = rows.st.value.copy()
            moved = np.zeros(rows.ids.size, dtype=bool)
            stop = np.zeros(rows.ids.size, dtype=bool)  # no ordinary step raises the measure
            regular = ~rows.probe
            if rows.probe.any():
                self._transfer_step(rows, moved, regular)
            if regular.any():
                self._ordinary_step(rows, regular, moved, stop, sigma_on)
            if moved.any():
                self._record(out, rows, moved, stop, old_value)
            if stop.any():
                if self.transfer:
                    rows.probe |= stop
                    rows.final |= stop
                else:
                    rows.done |= stop
                    rows.converged |= stop
        rows.converged |= rows.probe  # out of iterations while about to try transfers
        self._retire(out, rows.st, rows.ids, np.ones(rows.ids.size, dtype=bool), rows.converged)
        return out

    def _start(self, S0: np.ndarray, TH0: np.ndarray) -> tuple[_State, _ClimbStack]:
        """The feasible start states (snapped, projected, evaluated) and the output stack."""
        bd, ev = self.boundary, self.evaluator
        s, e, v = bd.locate(np.asarray(S0, dtype=float))
        th = bd.project(e, v, np.asarray(TH0, dtype=float))
        B = s.shape[0]
        pts = bd.points(s, e)
        value, cache = ev.evaluate(pts[..., 0], pts[..., 1], th)
        out = _ClimbStack(s.copy(), np.concatenate([pts, th[..., None]], axis=-1),
                          np.empty((B, self.max_iterations + 1)), np.ones(B, dtype=int),
                          np.ones(B, dtype=int), np.zeros(B, dtype=bool),
                          np.concatenate([pts, th[..., None]], axis=-1))
        out.history[:, 0] = value
        return _State(s, e, v, th, pts, value, cache), out

    def _transfer_step(self, rows: _Rows, moved: np.ndarray, regular: np.ndarray) -> None:
        """The rows probing corner transfers: the winners move (step size and stall count
        reset); a losing final probe ends its climb, a losing early one climbs on."""
        pi = np.flatnonzero(rows.probe)
        got, cand = self._transfers(rows.st.take(pi))
        won = pi[got]
        rows.st.put(won, cand)
        moved[won] = True
        rows.h[won] = self.initial_step
        rows.stalls[won] = 0
        lost = pi[~got]
        ends = lost[rows.final[lost]]
        rows.done[ends] = True
        rows.converged[ends] = True
        regular[lost[~rows.final[lost]]] = True  # an early probe failed: climb on
        rows.probe[:] = False
        rows.final[:] = False

    def _ordinary_step(self, rows: _Rows, regular: np.ndarray, moved: np.ndarray,
                       stop: np.ndarray, sigma_on: bool) -> None:
        """Eq. (5)'s step for the ``regular`` rows, by backtracking (NOTES P6): halve h on a
        decrease, x1.5 after a success; ``stop`` where the gradient vanishes or h fails."""
        st = rows.st
        gx, gy, gth = self.evaluator.log_gradient(st.pts[..., 0], st.pts[..., 1], st.cache)
        rate = self._rates(st, gx, gy)
        if sigma_on:
            rate = self._pin(st, rate)
        frozen = (np.abs(rate).max(axis=1) < 1e-12) & (np.abs(gth).max(axis=1) < 1e-12)
        stop |= regular & frozen
        pend = regular & ~frozen
        h = rows.h
        idx: slice | np.ndarray
        while pend.any():
            tiny = pend & (h <= _STEP_FLOOR)
            stop |= tiny
            pend &= ~tiny
            if not pend.any():
                break
            if pend.all():
                sub, idx = st, slice(None)
            else:
                idx = np.flatnonzero(pend)
                sub = st.take(idx)
            cand = self._trial(sub, rate[idx], gth[idx], h[idx], sigma_on)
            changed = (np.any(np.abs(cand.pts - sub.pts) > 1e-13, axis=(1, 2))
                       | np.any(np.abs(cand.th - sub.th) > 1e-13, axis=1))
            ok = (cand.value >= sub.value) & changed
            if isinstance(idx, slice):
                rows_ok = ok
                rows_bad = ~ok
            else:
                rows_ok = np.zeros(rows.ids.size, dtype=bool)
                rows_ok[idx[ok]] = True
                rows_bad = pend & ~rows_ok
            st.put_mask(rows_ok, cand, ok)
            moved |= rows_ok
            h = np.where(rows_ok, np.minimum(h * 1.5, _MAX_STEP),
                         np.where(rows_bad, h * 0.5, h))
            pend = rows_bad
        rows.h = h

    def _record(self, out: _ClimbStack, rows: _Rows, moved: np.ndarray, stop: np.ndarray,
                old_value: np.ndarray) -> None:
        """Record the accepted steps; ``stop`` a row that stalls (10 small gains) or creeps
        (100 steps < 0.01 %), and have the "transfer" rule probe on a plateau."""
        st = rows.st
        r = rows.ids[moved]
        out.history[r, out.count[r]] = st.value[moved]
        out.count[r] += 1
        gain = (st.value - old_value) / old_value
        rows.stalls = np.where(moved, np.where(gain < self.tolerance, rows.stalls + 1, 0),
                               rows.stalls)
        stop |= moved & (rows.stalls >= _STALL_ITERATIONS)
        back = out.count[r] - 1 - _WINDOW  # ... or creeps (a zigzag)
        if np.any(back >= 0):
            past = out.history[r, np.maximum(back, 0)]
            slow = np.zeros(rows.ids.size, dtype=bool)
            slow[moved] = (back >= 0) & (st.value[moved] < past * (1.0 + _WINDOW_GAIN))
            stop |= slow
        if self.transfer:  # try transfers early on a plateau, again before stopping
            rows.probe |= moved & (rows.stalls == _EARLY_PROBE_STALLS)

    def _retire(self, out: _ClimbStack, st: _State, ids: np.ndarray, mask: np.ndarray,
                converged: np.ndarray) -> None:
        r = ids[mask]
        if r.size == 0:
            return
        out.s[r] = st.s[mask]
        out.poses[r, :, :2] = st.pts[mask]
        out.poses[r, :, 2] = np.asarray(wrap_angle_rad(st.th[mask])).reshape(st.th[mask].shape)
        out.converged[r] = converged[mask]

    def _rates(self, cur: _State, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Eq. (5): signed arc-length rate of each phantom (+ CCW).

        s+ is the CCW tangent of the edge the phantom is on, s- the CW tangent (on a corner
        that of the edge ending there, NOTES P8); the phantom moves along the better one
        with speed D = max(G . s+, G . s-) if D > 0.
        """
        bd = self.boundary
        tp = bd.tangent[cur.e]
        d_plus = gx * tp[..., 0] + gy * tp[..., 1]
        d_minus = -d_plus
        corner = cur.v >= 0
        if corner.any():
            tm = bd.tangent_prev[cur.e]
            d_minus = np.where(corner, -(gx * tm[..., 0] + gy * tm[..., 1]), d_minus)
        D = np.maximum(d_plus, d_minus)
        return np.where(D > 0, np.where(d_plus >= d_minus, D, -D), 0.0)

    def _pairs(self, s: np.ndarray) -> PairSet:
        return find_pairs(s, self.boundary.perimeter, self.window)

    def _pin(self, c: _State, rate: np.ndarray) -> np.ndarray:
        """NOTES P10 shortcut: a pair sigma apart (to 1e-6, as :meth:`_separate` leaves
        them) whose motion closes it would have both moves undone by nearly every trial, so
        neither moves this iteration."""
        bd = self.boundary
        pairs = self._pairs(c.s)
        near = np.abs(pairs.dist(c.pts) - self.sigma) <= self.sigma * 1e-6
        if not near.any():
            return rate
        tan = np.where(((c.v >= 0) & (rate < 0))[..., None], bd.tangent_prev[c.e],
                       bd.tangent[c.e])
        xa, ya, xb, yb = pairs.ends(c.pts)
        vxa, vya, vxb, vyb = pairs.ends(rate[..., None] * tan)
        closing = ((xb - xa) * (vxb - vxa) + (yb - ya) * (vyb - vya)) < 0
        return np.where(pairs.any_of(near & closing), 0.0, rate)

    def _trial(self, c: _State, rate: np.ndarray, th_rate: np.ndarray, h: np.ndarray,
               separate: bool) -> _State:
        """One trial step of size h (per row)."""
        bd = self.boundary
        hh = h[:, None]
        corner = c.v >= 0
        ccw = bd.ext[c.e + 1] - c.s
        cw = np.where(corner, bd.length_prev[c.e], c.s - bd.cum[c.e])
        arc_h = hh if self.arc_scale == 1.0 else hh * self.arc_scale
        move = np.minimum(np.abs(rate) * arc_h, np.where(rate > 0, ccw, cw))  # P8: stop at
        s_try = c.s + np.sign(rate) * move                                  # the corner
        th_try = c.th + hh * th_rate
        if self.transfer and corner.any():
            # on a corner theta climbs in the union of both cones; a phantom leaves onto face
            # F only with theta in F's cone: if its theta is not, the step is evaluated both
            # ways, holding it on the corner and stepping it onto F with theta projected into
            # F's cone (NOTES P8, P9); the better is the trial
            th_union = bd.project(c.e, c.v, th_try)
            phi_f = np.where(rate > 0, bd.phi[c.e], bd.phi_prev[c.e])
            blocked = corner & (rate != 0) & ~bd.in_cone(phi_f, th_union)
            if blocked.any():
                hold = self._finish(c, np.where(blocked, c.s, s_try), th_try, separate)
                leave = self._finish(c, s_try, th_try, separate)
                return _State.pick(leave.value > hold.value, leave, hold)
        return self._finish(c, s_try, th_try, separate)

    def _finish(self, c: _State, s_try: np.ndarray, th_try: np.ndarray,
                separate: bool) -> _State:
        """Snap, keep sigma, project theta and evaluate a trial state."""
        bd = self.boundary
        s_new, e_new, v_new = bd.locate(s_try)
        pts = bd.points(s_new, e_new)
        if separate:
            s_new, e_new, v_new, pts = self._separate(c, s_new, e_new, v_new, pts)
        th_new = bd.project(e_new, v_new, th_try)
        value, cache = self.evaluator.evaluate(pts[..., 0], pts[..., 1], th_new)
        return _State(s_new, e_new, v_new, th_new, pts, value, cache)

    def _separate(self, c: _State, s_new: np.ndarray, e_new: np.ndarray,
                  v_new: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, ...]:
        """NOTES P10: a pair at least sigma apart stays so, a closer pair may only separate.

        A move that would bring a pair below sigma is first shortened to where the pair
        reaches sigma (within one step a phantom's path is a straight segment, since a step
        never passes a corner); a move that still breaks the rule is undone.
        """
        sigma = self.sigma
        moved = s_new != c.s
        if not moved.any():
            return s_new, e_new, v_new, pts
        pairs = self._pairs(s_new)  # every pair that can be closer than sigma
        d_new = pairs.dist(pts)
        close = (d_new < sigma) & (d_new < pairs.dist(c.pts) - 1e-12)
        bad = pairs.any_of(close) & moved
        rows = np.flatnonzero(bad.any(axis=-1))
        if rows.size == 0:
            return s_new, e_new, v_new, pts
        # only the rows with a violation from here on
        s0, e0, v0, p0 = c.s[rows], c.e[rows], c.v[rows], c.pts[rows]
        sn, pn, close, bad = s_new[rows], pts[rows], close[rows], bad[rows]
        pr = pairs.take(rows)
        # shorten: all phantoms move along their straight paths, p_i(t) = p_i + t u_i; for an
        # offending pair the first t in [0, 1] with |w + t du| = sigma (w = p_i - p_j,
        # du = u_i - u_j), or t = 0 if it starts closer than sigma and approaches
        uxa, uya, uxb, uyb = pr.ends(pn - p0)
        dux, duy = uxa - uxb, uya - uyb
        xa, ya, xb, yb = pr.ends(p0)
        wx, wy = xa - xb, ya - yb
        a = dux * dux + duy * duy
        bq = dux * wx + duy * wy
        target = sigma * (1.0 + 1e-9)
        cq = wx * wx + wy * wy - target * target
        disc = bq * bq - a * cq
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hit = np.where(bq >= 0, np.inf, np.where(
                cq < 0, 0.0, np.where(disc >= 0, (-bq - np.sqrt(np.maximum(disc, 0.0))) / a,
                                      np.inf)))
        t_hit = np.where(close, np.maximum(t_hit, 0.0), np.inf)  # only the offending pairs
        t = np.where(bad, np.clip(pr.min_of(t_hit), 0.0, 1.0), 1.0)
        P = self.boundary.perimeter
        delta = sn - s0
        delta -= P * np.rint(delta / P)
        sn, en, vn = self.boundary.locate(np.where(bad, s0 + t * delta, sn))
        pn = self.boundary.points(sn, en)
        still = sn != s0
        live = np.arange(len(rows))
        # the undo passes mix old and new positions: one pair set covers every mix (a pair
        # within the window in some mix is within it plus both moves at the new positions)
        moved_by = np.abs(sn - s0)
        moved_by = np.minimum(moved_by, P - moved_by).max(axis=1)
        pu = (self._pairs(sn) if self.window is None else
              find_pairs(sn, P, self.window + 2.0 * moved_by))
        d_before = pu.dist(p0)
        for _ in range(sn.shape[-1] + 1):  # undo whatever still breaks the rule
            pl = pu.take(live)
            d_new = pl.dist(pn[live])
            undo = pl.any_of((d_new < sigma) & (d_new < d_before[live] - 1e-12)) & still[live]
            hit = undo.any(axis=-1)
            if not hit.any():
                break
            live, undo = live[hit], undo[hit]
            sn[live] = np.where(undo, s0[live], sn[live])
            en[live] = np.where(undo, e0[live], en[live])
            vn[live] = np.where(undo, v0[live], vn[live])
            pn[live] = np.where(undo[..., None], p0[live], pn[live])
            still[live] &= ~undo
        s_new, e_new, v_new, pts = s_new.copy(), e_new.copy(), v_new.copy(), pts.copy()
        s_new[rows], e_new[rows], v_new[rows], pts[rows] = sn, en, vn, pn
        return s_new, e_new, v_new, pts

    def _transfers(self, c: _State) -> tuple[np.ndarray, _State]:
        """The "transfer" corner rule (NOTES P8, P9): every phantom on a corner whose theta
        lies outside a face's cone there is stepped onto that face with theta projected into
        the face's cone, by 1, 1/2, ... 1/32 of the face's length; per row the best trial
        that raises the measure and keeps sigma (P6, P10) is returned.

        Returns (mask over the rows of ``c`` that transfer, their new states).
        """
        bd = self.boundary
        corner = c.v >= 0
        nothing = np.zeros(len(c.s), dtype=bool)
        if not corner.any():
            return nothing, c.take(np.zeros(0, dtype=int))
        # the faces at a corner: edge e (leaving CCW, +1) and edge e - 1 (leaving CW, -1)
        groups = []
        for direction, phi in ((1.0, bd.phi[c.e]), (-1.0, bd.phi_prev[c.e])):
            rr, jj = np.nonzero(corner & ~bd.in_cone(phi, c.th))
            groups.append((rr, jj, np.full(rr.size, direction)))
        rr = np.concatenate([g[0] for g in groups])
        if rr.size == 0:
            return nothing, c.take(np.zeros(0, dtype=int))
        jj = np.concatenate([g[1] for g in groups])
        sense = np.concatenate([g[2] for g in groups])
        order = np.argsort(rr, kind="stable")
        rr, jj, sense = rr[order], jj[order], sense[order]
        e_at = c.e[rr, jj]
        face_len = np.where(sense > 0, bd.length[e_at], bd.length_prev[e_at])
        face_phi = np.where(sense > 0, bd.phi[e_at], bd.phi_prev[e_at])
        m = len(_TRANSFER_FRACTIONS)
        rr_m, jj_m = np.repeat(rr, m), np.repeat(jj, m)
        idx = np.arange(rr_m.size)
        S = c.s[rr_m]
        TH = c.th[rr_m]
        S[idx, jj_m] = c.s[rr_m, jj_m] + np.repeat(sense * face_len, m) * np.tile(
            _TRANSFER_FRACTIONS, rr.size)
        TH[idx, jj_m] = np.repeat(bd.into_cone(face_phi, c.th[rr, jj]), m)
        S, E, V = bd.locate(S)
        TH = bd.project(E, V, TH)
        pts = bd.points(S, E)
        ok = np.ones(rr_m.size, dtype=bool)
        if self.sigma > 0 and S.shape[1] > 1:
            before = c.pts[rr_m]  # the moved phantom to all others, before the transfer
            dxo = before[idx, jj_m, 0][:, None] - before[..., 0]
            dyo = before[idx, jj_m, 1][:, None] - before[..., 1]
            d_old = np.sqrt(dxo * dxo + dyo * dyo)
            diff = pts[idx, jj_m][:, None, :] - pts
            d_new = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)
            bad = (d_new < self.sigma) & (d_new < d_old - 1e-12)
            bad[idx, jj_m] = False
            ok = ~bad.any(axis=1)
        value, cache = self.evaluator.evaluate(pts[..., 0], pts[..., 1], TH)
        ok &= value > c.value[rr_m]
        if not ok.any():
            return nothing, c.take(np.zeros(0, dtype=int))
        score = np.where(ok, value, -np.inf)
        first = np.flatnonzero(np.diff(rr_m, prepend=-1))  # rr_m is sorted: one group a row
        best = np.maximum.reduceat(score, first)
        group = np.cumsum(np.diff(rr_m, prepend=-1) != 0) - 1
        pick = np.minimum.reduceat(np.where(score == best[group], idx, rr_m.size), first)
        pick = pick[np.isfinite(best)]
        cand = _State(S, E, V, TH, pts, value, cache).take(pick)
        got = nothing.copy()
        got[rr_m[pick]] = True
        return got, cand


def attachment_gradient_step(
    hull: ConvexHull,
    s_m: np.ndarray,
    theta_rad: np.ndarray,
    mass_kg: float,
    inertia_kg_m2: float,
    step: float,
    *,
    measure: CapabilityMeasure | None = None,
    cone_half_angle_rad: float = DEFAULT_ACHIEVABLE_CONE_RAD,
    min_separation_m: float = 0.5,
    corner_rule: str = "transfer",
) -> tuple[np.ndarray, np.ndarray, float]:
    """Eq. (5)'s update rule, one sampled step of size ``step`` (no backtracking).

    With ``G`` the gradient of log(measure) (the climb's scale-free form of V or alpha) at
    the phantoms ``(s_m, theta_rad)``, each phantom moves along the better boundary tangent
    by ``step * D``, ``D = max(G_xy . s+, G_xy . s-)``, only if D > 0 and never past a
    corner (NOTES P8); ``theta_i`` moves by ``step * dG/dtheta_i`` and is projected into the
    achievable cone (NOTES P9); sigma is kept (NOTES P10). Returns the new arc lengths, the
    thrust angles wrapped to (-pi, pi], and the measure there. The climb of
    :func:`generate_attachment_poses` repeats this with the step size chosen by
    backtracking so the measure never decreases (NOTES P6).

    Three phantoms at the middles of the +x, +y and -x faces of the paper's 3 m x 2 m
    object (s = 1, 3.5, 6 m), thrust angles near the inward normals:

    >>> hull = ConvexHull.rectangle(3.0, 2.0)
    >>> s0, th0 = np.array([1.0, 3.5, 6.0]), np.array([np.pi, -np.pi / 2 + 0.3, 0.2])
    >>> s1, th1, v1 = attachment_gradient_step(hull, s0, th0, 1000.0, 1083.0, 0.01)
    >>> s1.round(4).tolist(), th1.round(4).tolist()  # all three move clockwise
    ([0.971, 3.4945, 5.9727], [-3.104, -1.2678, 0.2493])
    >>> from controllers.attachment import poses_from_phantoms
    >>> v0 = CapabilityMeasure().value(poses_from_phantoms(hull, s0, th0), 1000.0, 1083.0)
    >>> round(v0 * 1e10, 3), round(v1 * 1e10, 3)  # V of eq. (3) rises by half
    (3.171, 4.909)
    """
    climber = _Climber(hull, mass_kg, inertia_kg_m2, measure or CapabilityMeasure(),
                       cone_half_angle_rad, min_separation_m, 1, step, 0.0, corner_rule)
    st, _ = climber._start(np.atleast_2d(np.asarray(s_m, float)),
                           np.atleast_2d(np.asarray(theta_rad, float)))
    gx, gy, gth = climber.evaluator.log_gradient(st.pts[..., 0], st.pts[..., 1], st.cache)
    rate = climber._rates(st, gx, gy)
    separate = climber.sigma > 0 and st.s.shape[1] > 1
    if separate:
        rate = climber._pin(st, rate)
    new = climber._trial(st, rate, gth, np.array([float(step)]), separate)
    theta = np.asarray(wrap_angle_rad(new.th[0]), dtype=float).reshape(new.th[0].shape)
    return new.s[0].copy(), theta, float(new.value[0])
