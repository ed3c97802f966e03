"""Eq. (5), sampled: the climb of the capability measure, vectorised over a stack of starts
(the rules are in :mod:`controllers.attachment`).
"""

from __future__ import annotations

import numpy as np

from controllers.angles import wrap_angle_rad
from controllers.attachment.boundary import _Boundary
from controllers.attachment.measure import CapabilityMeasure, _Evaluator
from controllers.attachment.phantoms import _pairwise
from controllers.attachment.results import _ClimbStack, _State
from controllers.hull import ConvexHull

_STEP_FLOOR = 1e-10  # backtracking gives up below this step size


_MAX_STEP = 10.0


_STALL_ITERATIONS = 10  # consecutive gains below the tolerance that end a climb


_EARLY_PROBE_STALLS = 3  # ... that make the "transfer" rule try corner transfers


_WINDOW, _WINDOW_GAIN = 100, 1e-4  # a climb also ends if 100 steps raised V < 0.01 %


_TRANSFER_FRACTIONS = 2.0 ** -np.arange(6)  # transfer trial arc lengths / the face's length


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

    def climb(self, S0: np.ndarray, TH0: np.ndarray) -> _ClimbStack:
        """Climb every row of (S0, TH0): feasible arc lengths and thrust angles, (B, n).

        The rows still climbing are kept compact; per iteration each takes at most one
        accepted step (an ordinary step found by backtracking, or a corner transfer).
        """
        bd, ev = self.boundary, self.evaluator
        s, e, v = bd.locate(np.asarray(S0, dtype=float))
        th = bd.project(e, v, np.asarray(TH0, dtype=float))
        B, n = s.shape
        pts = bd.points(s, e)
        value, cache = ev.evaluate(pts[..., 0], pts[..., 1], th)
        st = _State(s, e, v, th, pts, value, cache)
        out = _ClimbStack(s.copy(), np.concatenate([pts, th[..., None]], axis=-1),
                          np.empty((B, self.max_iterations + 1)), np.ones(B, dtype=int),
                          np.ones(B, dtype=int), np.zeros(B, dtype=bool),
                          np.concatenate([pts, th[..., None]], axis=-1))
        out.history[:, 0] = value
        ids = np.arange(B)  # output rows of the rows still climbing
        h = np.full(B, self.initial_step)
        stalls = np.zeros(B, dtype=int)
        probe = np.zeros(B, dtype=bool)  # this iteration tries corner transfers
        final = np.zeros(B, dtype=bool)  # ... and stops if none raises the measure
        done = ~(value > 0)  # a degenerate start (V = 0) has no gradient to follow
        converged = np.zeros(B, dtype=bool)
        sigma_on = self.sigma > 0 and n > 1

        for k in range(1, self.max_iterations + 1):
            if done.any():  # retire finished rows, keep the rest compact
                self._retire(out, st, ids, done, converged)
                keep = np.flatnonzero(~done)
                st, ids, h = st.take(keep), ids[keep], h[keep]
                stalls, probe, final = stalls[keep], probe[keep], final[keep]
                done, converged = done[keep], converged[keep]
            if ids.size == 0:
                break
            out.iterations[ids] = k
            old_value = st.value.copy()
            moved = np.zeros(ids.size, dtype=bool)
            stop = np.zeros(ids.size, dtype=bool)  # no ordinary step raises the measure
            regular = ~probe
            if probe.any():
                pi = np.flatnonzero(probe)
                got, cand = self._transfers(st.take(pi))
                won = pi[got]
                st.put(won, cand)
                moved[won] = True
                h[won] = self.initial_step
                stalls[won] = 0
                lost = pi[~got]
                ends = lost[final[lost]]
                done[ends] = True
                converged[ends] = True
                regular[lost[~final[lost]]] = True  # an early probe failed: climb on
                probe[:] = False
                final[:] = False
            if regular.any():
                gx, gy, gth = ev.log_gradient(st.pts[..., 0], st.pts[..., 1], st.cache)
                rate = self._rates(st, gx, gy)
                d_old = _pairwise(st.pts) if sigma_on else None
                if sigma_on:
                    rate = self._pin(st, rate, d_old)
                frozen = (np.abs(rate).max(axis=1) < 1e-12) & (np.abs(gth).max(axis=1) < 1e-12)
                stop |= regular & frozen
                pend = regular & ~frozen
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
                    cand = self._trial(sub, rate[idx], gth[idx], h[idx],
                                       None if d_old is None else d_old[idx])
                    changed = (np.any(np.abs(cand.pts - sub.pts) > 1e-13, axis=(1, 2))
                               | np.any(np.abs(cand.th - sub.th) > 1e-13, axis=1))
                    ok = (cand.value >= sub.value) & changed
                    if isinstance(idx, slice):
                        rows_ok = ok
                        rows_bad = ~ok
                    else:
                        rows_ok = np.zeros(ids.size, dtype=bool)
                        rows_ok[idx[ok]] = True
                        rows_bad = pend & ~rows_ok
                    st.put_mask(rows_ok, cand, ok)
                    moved |= rows_ok
                    h = np.where(rows_ok, np.minimum(h * 1.5, _MAX_STEP),
                                 np.where(rows_bad, h * 0.5, h))
                    pend = rows_bad
            if moved.any():
                r = ids[moved]
                out.history[r, out.count[r]] = st.value[moved]
                out.count[r] += 1
                gain = (st.value - old_value) / old_value
                stalls = np.where(moved, np.where(gain < self.tolerance, stalls + 1, 0), stalls)
                stop |= moved & (stalls >= _STALL_ITERATIONS)
                back = out.count[r] - 1 - _WINDOW  # ... or creeps (a zigzag)
                if np.any(back >= 0):
                    past = out.history[r, np.maximum(back, 0)]
                    slow = np.zeros(ids.size, dtype=bool)
                    slow[moved] = (back >= 0) & (st.value[moved] < past * (1.0 + _WINDOW_GAIN))
                    stop |= slow
                if self.transfer:  # try transfers early on a plateau, again before stopping
                    probe |= moved & (stalls == _EARLY_PROBE_STALLS)
            if stop.any():
                if self.transfer:
                    probe |= stop
                    final |= stop
                else:
                    done |= stop
                    converged |= stop
        converged |= probe  # out of iterations while about to try transfers
        self._retire(out, st, ids, np.ones(ids.size, dtype=bool), converged)
        return out

    def sweep(self, S: np.ndarray, TH: np.ndarray, grid: tuple[np.ndarray, ...],
              thetas: int = 9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coordinate sweeps of the global method: for each row of (S, TH) and each phantom
        in turn, move it to the candidate pose that raises the measure most with the others
        fixed, keeping every pair sigma apart (NOTES P9, P10). Candidates: the grid, and the
        points sigma (along the boundary) either side of every other phantom, with
        ``thetas`` angles across the cone there. Returns (s, theta, changed)."""
        bd, ev = self.boundary, self.evaluator
        gs, _, _, gth, gpts = grid
        s, e, v = bd.locate(np.asarray(S, dtype=float))
        th = bd.project(e, v, np.asarray(TH, dtype=float))
        pts = bd.points(s, e)
        value, _ = ev.evaluate(pts[..., 0], pts[..., 1], th)
        R, n = s.shape
        u = np.linspace(-1.0, 1.0, thetas) if thetas > 1 else np.zeros(1)
        changed = np.zeros(R, dtype=bool)
        for j in range(n):
            cs, cth, cpts = gs[None, :], gth[None, :], gpts[None, :, :]
            if n > 1 and self.sigma > 0:  # packed against a neighbour, at sigma
                nb = np.delete(s, j, axis=1)
                ns = np.concatenate([nb - self.sigma * (1 + 1e-6), nb + self.sigma * (1 + 1e-6)],
                                    axis=1)
                ns, ne, nv = bd.locate(np.repeat(ns, len(u), axis=1))
                nth = bd.project(ne, nv, bd.phi[ne] + bd.cone * np.tile(u, ns.shape[1] // len(u)))
                cs = np.concatenate([np.broadcast_to(cs, (R, len(gs))), ns], axis=1)
                cth = np.concatenate([np.broadcast_to(cth, (R, len(gs))), nth], axis=1)
                cpts = np.concatenate([np.broadcast_to(cpts, (R, len(gs), 2)),
                                       bd.points(ns, ne)], axis=1)
            G = cs.shape[1]
            X = np.repeat(pts[:, None, :, 0], G, axis=1)
            Y = np.repeat(pts[:, None, :, 1], G, axis=1)
            T = np.repeat(th[:, None, :], G, axis=1)
            X[:, :, j], Y[:, :, j], T[:, :, j] = cpts[..., 0], cpts[..., 1], cth
            vals, _ = ev.evaluate(X, Y, T)  # (R, G)
            if self.sigma > 0 and n > 1:
                others = np.delete(pts, j, axis=1)  # (R, n-1, 2)
                d = cpts[:, :, None, :] - others[:, None, :, :]
                ok = np.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= self.sigma**2, axis=-1)
                vals = np.where(ok, vals, -np.inf)
            g = np.argmax(vals, axis=1)
            rows = np.arange(R)
            best = vals[rows, g]
            better = best > value * (1.0 + 1e-9)
            if better.any():
                cs_b = np.broadcast_to(cs, (R, G))
                cth_b = np.broadcast_to(cth, (R, G))
                cp_b = np.broadcast_to(cpts, (R, G, 2))
                s[better, j] = cs_b[rows, g][better]
                th[better, j] = cth_b[rows, g][better]
                pts[better, j] = cp_b[rows, g][better]
                value = np.where(better, best, value)
                changed |= better
        return s, th, changed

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

    def _pin(self, c: _State, rate: np.ndarray, d_old: np.ndarray) -> np.ndarray:
        """NOTES P10 shortcut: a pair sigma apart (to 1e-6, as :meth:`_separate` leaves
        them) whose motion closes it would have both moves undone by nearly every trial, so
        neither moves this iteration."""
        bd = self.boundary
        near = np.abs(d_old - self.sigma) <= self.sigma * 1e-6
        if not near.any():
            return rate
        tan = np.where(((c.v >= 0) & (rate < 0))[..., None], bd.tangent_prev[c.e],
                       bd.tangent[c.e])
        vx, vy = rate * tan[..., 0], rate * tan[..., 1]
        x, y = c.pts[..., 0], c.pts[..., 1]
        closing = ((x[..., None, :] - x[..., :, None]) * (vx[..., None, :] - vx[..., :, None])
                   + (y[..., None, :] - y[..., :, None]) * (vy[..., None, :] - vy[..., :, None])
                   ) < 0
        return np.where(np.any(near & closing, axis=-1), 0.0, rate)

    def _trial(self, c: _State, rate: np.ndarray, th_rate: np.ndarray, h: np.ndarray,
               d_old: np.ndarray | None) -> _State:
        """One trial step of size h (per row)."""
        bd = self.boundary
        hh = h[:, None]
        corner = c.v >= 0
        ccw = bd.ext[c.e + 1] - c.s
        cw = np.where(corner, bd.length_prev[c.e], c.s - bd.cum[c.e])
        move = np.minimum(np.abs(rate) * hh, np.where(rate > 0, ccw, cw))  # P8: stop at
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
                hold = self._finish(c, np.where(blocked, c.s, s_try), th_try, d_old)
                leave = self._finish(c, s_try, th_try, d_old)
                return _State.pick(leave.value > hold.value, leave, hold)
        return self._finish(c, s_try, th_try, d_old)

    def _finish(self, c: _State, s_try: np.ndarray, th_try: np.ndarray,
                d_old: np.ndarray | None) -> _State:
        """Snap, keep sigma, project theta and evaluate a trial state."""
        bd = self.boundary
        s_new, e_new, v_new = bd.locate(s_try)
        pts = bd.points(s_new, e_new)
        if d_old is not None:
            s_new, e_new, v_new, pts = self._separate(c, d_old, s_new, e_new, v_new, pts)
        th_new = bd.project(e_new, v_new, th_try)
        value, cache = self.evaluator.evaluate(pts[..., 0], pts[..., 1], th_new)
        return _State(s_new, e_new, v_new, th_new, pts, value, cache)

    def _separate(self, c: _State, d_old: np.ndarray, s_new: np.ndarray, e_new: np.ndarray,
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
        close = _pairwise(pts)
        close = (close < sigma) & (close < d_old - 1e-12)
        bad = np.any(close, axis=-1) & moved
        rows = np.flatnonzero(bad.any(axis=-1))
        if rows.size == 0:
            return s_new, e_new, v_new, pts
        # only the rows with a violation from here on
        s0, e0, v0, p0 = c.s[rows], c.e[rows], c.v[rows], c.pts[rows]
        sn, pn, close, bad, do = s_new[rows], pts[rows], close[rows], bad[rows], d_old[rows]
        # shorten: all phantoms move along their straight paths, p_i(t) = p_i + t u_i; for an
        # offending pair the first t in [0, 1] with |w + t du| = sigma (w = p_i - p_j,
        # du = u_i - u_j), or t = 0 if it starts closer than sigma and approaches
        ux, uy = pn[..., 0] - p0[..., 0], pn[..., 1] - p0[..., 1]
        dux = ux[:, :, None] - ux[:, None, :]
        duy = uy[:, :, None] - uy[:, None, :]
        wx = p0[..., 0][:, :, None] - p0[..., 0][:, None, :]
        wy = p0[..., 1][:, :, None] - p0[..., 1][:, None, :]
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
        t = np.where(bad, np.clip(np.min(t_hit, axis=-1), 0.0, 1.0), 1.0)
        P = self.boundary.perimeter
        delta = sn - s0
        delta -= P * np.rint(delta / P)
        sn, en, vn = self.boundary.locate(np.where(bad, s0 + t * delta, sn))
        pn = self.boundary.points(sn, en)
        still = sn != s0
        live = np.arange(len(rows))
        for _ in range(sn.shape[-1] + 1):  # undo whatever still breaks the rule
            d_new = _pairwise(pn[live])
            undo = np.any((d_new < sigma) & (d_new < do[live] - 1e-12), axis=-1) & still[live]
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
            d_old = _pairwise(c.pts[rr_m])[idx, jj_m]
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
