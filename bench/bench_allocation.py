"""Benchmark of the thrust allocators: how much of the demand each one delivers, how fast.

Methods: ``pinv`` (J+ A, then the uniform scale of eq. 8, NOTES P16), ``paper`` (the
null-space redistribution of ref. [19], NOTES P15, then eq. 8), ``optimal``
(controllers/allocation_optimal/: the exact largest s, then least norm) and the HiGHS LP
reference (``scipy.optimize.linprog(method="highs")`` on a row- and column-scaled LP); the
same LP through ``highspy`` (HiGHS's own Python API, one reused ``Highs`` object, no scipy
layer) when it is installed.

Each case: n = 3..64 vessels, attached around a random convex hull (thrust within +-60 deg
of the inward normal) or at random body points (any thrust angle); lumped mass 200-5000 kg;
asymmetric limits (forward 50-2000 N, reverse 5-100 % of it); a demand direction uniform in
the (m, m, I_z)-weighted space (10 % pure surge, sway or yaw), with a magnitude from 0.1x to
100x what the plain pseudo-inverse reaches along it. s is the achieved fraction of the demand
along its direction (for ``paper`` and ``pinv``: the component of J q along A). A method
"matches" when |s - s_LP| <= 1e-6 s_LP.

Times (bench/timing.py): per case, every method runs in turn, the order alternating between
``--rounds`` rounds (default 3); each call is timed in CPU time of the process
(time.process_time_ns) and a method's time on a case is its minimum over the rounds. Speed
ratios are per case (t_HiGHS / t_optimal on the same case) and reported as a distribution.
A second section times ``optimal`` against both HiGHS interfaces at n = 4, 8, 16, 64
vessels, split by regime: saturated (LP s < 1: eq. 8's territory), reachable with J+ A over
a limit, and J+ A within the limits. A third section times ``allocate_optimal_batch`` (one
swarm, many demands) against single calls and HiGHS. A closed-form section checks cases with
a known optimum.

Usage: ``python bench/bench_allocation.py [--cases N] [--grid-cases N] [--rounds R]
[--seed S] [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from controllers.attachment import DEFAULT_ACHIEVABLE_CONE_RAD

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from scipy.optimize import linprog  # noqa: E402  (reference only; not in the control path)

from controllers.allocation import (  # noqa: E402
    allocate_null_space_redistribution,
    allocate_pinv_scaled,
    pseudo_inverse,
    uniform_thrust_scale,
)
from controllers.allocation_optimal import allocate_optimal, allocate_optimal_batch  # noqa: E402
from controllers.capability import thrust_jacobian  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import HOW_MEASURED, format_ratio, ratio_stats, time_interleaved  # noqa: E402

try:  # HiGHS's own Python API (the dev extra installs it); the bench runs without it
    import highspy
except ImportError:  # pragma: no cover
    highspy = None

MATCH_RTOL = 1e-6
METHODS = ("pinv", "paper", "optimal", "highs") + (("highspy",) if highspy else ())
LABELS = {
    "pinv": "pinv + scale (eq. 8)",
    "paper": "paper redistribution (P15 + eq. 8)",
    "optimal": "optimal (exact)",
    "highs": "HiGHS LP reference (scipy linprog)",
    "highspy": "HiGHS via highspy",
}
GRID_N = (4, 8, 16, 64)
REGIMES = ("saturated", "reachable", "pinv fits")
REGIME_LABELS = {
    "saturated": "saturated (LP s < 1)",
    "reachable": "reachable, J+ A over a limit",
    "pinv fits": "J+ A within the limits",
}


# --- reference LP -------------------------------------------------------------------------


def highs_scale(J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray) -> float:
    """max s in [0, 1] with J q = s A, -rev <= q <= fwd, by HiGHS.

    Well posed: thrusts normalised by their limit span, rows of J by their norms (the 1/m
    and r/I_z rows differ by orders of magnitude), s through a unit-norm column. Raises if
    HiGHS does not report an optimum.
    """
    n = J.shape[1]
    span = fwd + rev
    Jc = J * span
    rn = np.linalg.norm(Jc, axis=1)
    Js = Jc / rn[:, None]
    As = A / rn
    sigma = float(np.linalg.norm(As))
    if sigma == 0.0:
        return 1.0
    A_eq = np.hstack([Js, -(As / sigma)[:, None]])
    c = np.zeros(n + 1)
    c[-1] = -1.0
    bounds = np.empty((n + 1, 2))
    bounds[:n, 0] = -rev / span
    bounds[:n, 1] = fwd / span
    bounds[n] = (0.0, sigma)
    res = linprog(
        c,
        A_eq=A_eq,
        b_eq=np.zeros(3),
        bounds=bounds,
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    if res.status != 0:
        raise RuntimeError(f"HiGHS reference failed (status {res.status}): {res.message}")
    return float(res.x[-1] / sigma)


def _scaled_lp(J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray):
    """The LP of :func:`highs_scale` as arrays: (A_eq, lower, upper, sigma)."""
    span = fwd + rev
    Jc = J * span
    rn = np.sqrt(np.einsum("ij,ij->i", Jc, Jc))
    As = A / rn
    sigma = float(np.sqrt(As @ As))
    A_eq = np.hstack([Jc / rn[:, None], -(As / sigma)[:, None]])
    return A_eq, np.append(-rev / span, 0.0), np.append(fwd / span, sigma), sigma


_HIGHS = None


def _highs_instance():
    """One reused ``highspy.Highs`` (its banner, printed on construction, goes to /dev/null)."""
    global _HIGHS
    if _HIGHS is None:
        sys.stdout.flush()
        saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
        h.setOptionValue("output_flag", False)
        h.setOptionValue("primal_feasibility_tolerance", 1e-10)
        h.setOptionValue("dual_feasibility_tolerance", 1e-10)
        _HIGHS = h
    return _HIGHS


def highspy_scale(J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray) -> float:
    """The same LP as :func:`highs_scale`, passed to HiGHS through highspy directly (column-
    wise dense matrix, one ``Highs`` object reused across calls: what a caller who wanted
    HiGHS in a control loop would write). Raises if HiGHS does not report an optimum."""
    n = J.shape[1]
    A_eq, lower, upper, sigma = _scaled_lp(J, A, fwd, rev)
    if sigma == 0.0:
        return 1.0
    h = _highs_instance()
    lp = highspy.HighsLp()
    lp.num_col_ = n + 1
    lp.num_row_ = 3
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    lp.col_cost_ = cost
    lp.col_lower_ = lower
    lp.col_upper_ = upper
    lp.row_lower_ = np.zeros(3)
    lp.row_upper_ = np.zeros(3)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.arange(0, 3 * (n + 2), 3, dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(3, dtype=np.int32), n + 1)
    lp.a_matrix_.value_ = A_eq.T.ravel()
    h.passModel(lp)
    h.run()
    if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        raise RuntimeError(f"highspy reference failed: {h.modelStatusToString(h.getModelStatus())}")
    return float(h.getSolution().col_value[n] / sigma)


# --- random cases -------------------------------------------------------------------------


def _convex_polygon(rng: np.random.Generator) -> np.ndarray:
    """3-9 vertices on a random ellipse (so convex), counter-clockwise, random rotation."""
    k = int(rng.integers(3, 10))
    ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
    while np.min(np.diff(np.append(ang, ang[0] + 2 * np.pi))) < 0.15:
        ang = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
    ax, by = rng.uniform(0.5, 5.0, 2)
    rot = rng.uniform(0.0, np.pi)
    pts = np.column_stack([ax * np.cos(ang), by * np.sin(ang)])
    c, s = math.cos(rot), math.sin(rot)
    return pts @ np.array([[c, s], [-s, c]])


def make_case(rng: np.random.Generator, n_vessels: int | None = None) -> dict:
    """One random swarm and demand (see the module docstring); J is well conditioned.
    ``n_vessels`` fixes n (default: uniform in 3..64)."""
    while True:
        n = int(rng.integers(3, 65)) if n_vessels is None else n_vessels
        mass = float(rng.uniform(200.0, 5000.0))
        hull = rng.random() < 0.5
        if hull:
            poly = _convex_polygon(rng)
            edges = np.roll(poly, -1, axis=0) - poly
            lengths = np.linalg.norm(edges, axis=1)
            e = rng.choice(len(poly), n, p=lengths / lengths.sum())
            t = rng.uniform(0.0, 1.0, n)
            xy = poly[e] + t[:, None] * edges[e]
            inward = np.arctan2(edges[e, 0], -edges[e, 1])  # left normal of a CCW edge
            th = inward + rng.uniform(-DEFAULT_ACHIEVABLE_CONE_RAD, DEFAULT_ACHIEVABLE_CONE_RAD, n)
            extent = np.ptp(poly, axis=0)
        else:
            extent = rng.uniform(1.0, 10.0, 2)
            xy = rng.uniform(-0.5, 0.5, (n, 2)) * extent
            th = rng.uniform(-np.pi, np.pi, n)
        inertia = mass * float(extent @ extent) / 12.0 * float(rng.uniform(0.5, 2.0))
        J = thrust_jacobian(np.column_stack([xy, th]), mass, inertia)
        w = np.array([mass, mass, inertia])
        if np.linalg.cond(w[:, None] * J) > 1e8:
            continue
        fwd = rng.uniform(50.0, 2000.0, n)
        rev = fwd * rng.uniform(0.05, 1.0, n)
        if rng.random() < 0.1:
            u = np.zeros(3)
            u[rng.integers(3)] = rng.choice([-1.0, 1.0])
        else:
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
        d = u / w
        q1 = pseudo_inverse(J) @ d
        reach = uniform_thrust_scale(q1 * 1e12, fwd, rev) * 1e12  # pinv reach along d
        A = d * reach * 10.0 ** rng.uniform(-1.0, 2.0)
        return {"J": J, "A": A, "fwd": fwd, "rev": rev, "w": w, "n": n, "hull": hull}


def _scale_along(case: dict, q: np.ndarray) -> float:
    wa = case["w"] * case["A"]
    return float((case["w"] * (case["J"] @ q)) @ wa / (wa @ wa))


# --- closed-form cases --------------------------------------------------------------------


def _water_fill(limits: np.ndarray, total: float) -> np.ndarray:
    lo_c, hi_c = 0.0, float(np.max(limits))
    for _ in range(200):
        c = 0.5 * (lo_c + hi_c)
        lo_c, hi_c = (c, hi_c) if np.minimum(limits, c).sum() < total else (lo_c, c)
    return np.minimum(limits, 0.5 * (lo_c + hi_c))


def _square(rng: np.random.Generator, pairs: int, symmetric: bool):
    L = 2.0
    ys = rng.uniform(0.2, 1.8, pairs)
    xs = rng.uniform(0.2, 1.8, pairs)
    poses = np.vstack(
        [
            np.column_stack([np.full(pairs, -L), ys, np.zeros(pairs)]),
            np.column_stack([np.full(pairs, -L), -ys, np.zeros(pairs)]),
            np.column_stack([xs, np.full(pairs, -L), np.full(pairs, np.pi / 2)]),
            np.column_stack([-xs, np.full(pairs, -L), np.full(pairs, np.pi / 2)]),
        ]
    )
    f = rng.uniform(100.0, 800.0, 2 * pairs)
    r = f if symmetric else f * rng.uniform(0.1, 1.0, 2 * pairs)
    fwd = np.concatenate([f[:pairs], f[:pairs], f[pairs:], f[pairs:]])
    rev = np.concatenate([r[:pairs], r[:pairs], r[pairs:], r[pairs:]])
    return thrust_jacobian(poses, 1500.0, 2000.0), fwd, rev


def _case(name: str, J: np.ndarray, A: np.ndarray, fwd: np.ndarray, rev: np.ndarray,
          s: float, q: np.ndarray) -> dict:
    return {"name": name, "J": J, "A": A, "fwd": fwd, "rev": rev, "s": s, "q": q}


def _surge_cases(rng: np.random.Generator) -> list[dict]:
    """Square formations pushed along x at 0.6x, 2.5x and 80x what they can give: the
    forward units water-fill the demand (scaled down past 1x)."""
    out = []
    for pairs in (1, 3, 6):
        J, fwd, rev = _square(rng, pairs, symmetric=False)
        k = 2 * pairs
        for frac in (0.6, 2.5, 80.0):
            s = min(1.0, 1.0 / frac)
            a = frac * fwd[:k].sum() / 1500.0
            q = np.zeros(len(fwd))
            q[:k] = _water_fill(fwd[:k], s * frac * fwd[:k].sum())
            out.append(_case(f"square surge, {4 * pairs} units, {frac}x", J,
                             np.array([a, 0.0, 0.0]), fwd, rev, s, q))
    return out


def _yaw_cases(rng: np.random.Generator) -> list[dict]:
    """Symmetric squares asked for 3x the yaw they can give: every unit at full thrust."""
    out = []
    for pairs in (1, 4):
        J, fwd, rev = _square(rng, pairs, symmetric=True)
        t_max = float(np.abs(J[2] * 2000.0) @ fwd)
        out.append(_case(f"square pure yaw, {4 * pairs} units, 3x", J,
                         np.array([0.0, 0.0, 3.0 * t_max / 2000.0]), fwd, rev, 1.0 / 3.0,
                         np.sign(J[2]) * fwd))
    return out


def _rank1_cases() -> list[dict]:
    """Every unit along x: 2x the surge they can give, and a demand outside range(J)."""
    n = 5
    J1 = thrust_jacobian(
        np.column_stack([np.linspace(-2, 2, n), np.zeros(n), np.zeros(n)]), 1000.0, 1200.0
    )
    f1 = np.array([100.0, 200.0, 300.0, 400.0, 500.0])
    return [
        _case("rank 1 (all along x), 2x", J1, np.array([3.0, 0.0, 0.0]), f1, f1 / 2, 0.5, f1),
        _case("rank 1, demand outside range(J)", J1, np.array([1.0, 0.1, 0.0]), f1, f1 / 2,
              0.0, np.zeros(n)),
    ]


def _vertex_cases(rng: np.random.Generator) -> list[dict]:
    """Demands at a vertex of the reachable set (every unit at a limit): s = 1 there."""
    out = []
    for k in range(3):
        m = 12
        poses = np.column_stack(
            [rng.uniform(-2, 2, m), rng.uniform(-1, 1, m), rng.uniform(-np.pi, np.pi, m)]
        )
        J = thrust_jacobian(poses, 1000.0, 1200.0)
        fwd = rng.uniform(50, 500, m)
        rev = fwd * rng.uniform(0.1, 1, m)
        q = np.where(rng.normal(size=3) @ J > 0, fwd, -rev)
        out.append(_case(f"demand at a vertex of the reachable set #{k + 1}", J, J @ q, fwd,
                         rev, 1.0, q))
    return out


def closed_form_cases(seed: int) -> list[dict]:
    """Cases whose optimum (s, and q where unique or known) follows from symmetry."""
    rng = np.random.default_rng(seed)
    out = _surge_cases(rng) + _yaw_cases(rng) + _rank1_cases() + _vertex_cases(rng)
    first, second = out[0], out[1]  # the smallest square's surge at 0.6x and at 2.5x
    out.append(_case("every vessel duplicated (degenerate LP)",
                     np.repeat(first["J"], 2, axis=1), second["A"] * 2,
                     np.repeat(first["fwd"], 2), np.repeat(first["rev"], 2), second["s"],
                     np.repeat(second["q"], 2)))
    return out


def check_closed_form(seed: int) -> list[dict]:
    rows = []
    for c in closed_form_cases(seed):
        r = allocate_optimal(c["J"], c["A"], c["fwd"], c["rev"])
        s_err = abs(r.scale - c["s"])
        q_err = float(np.max(np.abs(r.thrust_n - c["q"]))) / float(np.max(c["fwd"]))
        rows.append(
            {
                "name": c["name"],
                "s_expected": c["s"],
                "s": r.scale,
                "s_err": s_err,
                "q_err": q_err,
                "ok": s_err <= 1e-9 and q_err <= 1e-7,
            }
        )
    return rows


# --- the run ------------------------------------------------------------------------------


def _call(method: str, c: dict) -> float:
    J, A, fwd, rev = c["J"], c["A"], c["fwd"], c["rev"]
    if method == "pinv":
        return allocate_pinv_scaled(J, A, fwd, rev).scale
    if method == "paper":
        return _scale_along(c, allocate_null_space_redistribution(J, A, fwd, rev).thrust_n)
    if method == "optimal":
        r = allocate_optimal(J, A, fwd, rev)
        c["optimal_result"] = r
        return r.scale
    if method == "highspy":
        return highspy_scale(J, A, fwd, rev)
    return highs_scale(J, A, fwd, rev)


def _time_methods(
    methods: tuple[str, ...], data: list[dict], rounds: int, progress: str | None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Interleaved CPU times (bench/timing.py) and each method's answer s on every case."""
    s = {m: np.empty(len(data)) for m in methods}

    def keep(name: str, k: int, value: object) -> None:
        s[name][k] = value

    step = max(len(data) // 10, 1)

    def show(done: int, total: int) -> None:
        if progress and (done % step == 0 or done == total):
            print(f"[{progress}] {done}/{total}", file=sys.stderr, flush=True)

    t = time_interleaved(
        {m: (lambda c, m=m: _call(m, c)) for m in methods},
        data,
        rounds=rounds,
        warmup=min(20, len(data)),
        on_result=keep,
        progress=show,
    )
    return t, s


def _regime(s_lp: float, pinv_scale: float) -> str:
    if s_lp < 1.0 - 1e-9:
        return "saturated"
    return "pinv fits" if pinv_scale >= 1.0 else "reachable"


def run_grid(
    cases_per_n: int = 300, seed: int = 0, rounds: int = 3, progress: bool = False
) -> dict:
    """``optimal`` against scipy's HiGHS and highspy at n = 4, 8, 16, 64 vessels, by regime."""
    methods = ("optimal", "highs") + (("highspy",) if highspy else ())
    out: dict = {}
    for n in GRID_N:
        rng = np.random.default_rng([seed, n])
        data = [make_case(rng, n) for _ in range(cases_per_n)]
        t, s = _time_methods(methods, data, rounds, f"grid n={n}" if progress else None)
        pinv = np.array([allocate_pinv_scaled(c["J"], c["A"], c["fwd"], c["rev"]).scale
                         for c in data])
        regime = np.array([_regime(a, b) for a, b in zip(s["highs"], pinv, strict=True)])
        rel = np.abs(s["optimal"] - s["highs"]) / np.maximum(s["highs"], 1e-300)
        for c in data:
            c.pop("optimal_result", None)
        for reg in REGIMES:
            sel = regime == reg
            if not sel.any():
                continue
            row = {
                "cases": int(sel.sum()),
                "all_match": bool(np.all(rel[sel] <= MATCH_RTOL)),
                "median_us": {m: float(np.median(t[m][sel]) * 1e6) for m in methods},
                "vs_highs": ratio_stats(t["highs"][sel], t["optimal"][sel]),
            }
            if "highspy" in methods:
                row["vs_highspy"] = ratio_stats(t["highspy"][sel], t["optimal"][sel])
                row["highspy_match"] = bool(
                    np.all(np.abs(s["highspy"][sel] - s["highs"][sel])
                           <= MATCH_RTOL * np.maximum(s["highs"][sel], 1e-300)))
            out[f"{n}/{reg}"] = row
    return out


_BATCH_METHODS = {
    "batch": lambda c: allocate_optimal_batch(c[0], c[1], c[2], c[3]),
    "single": lambda c: [allocate_optimal(c[0], x, c[2], c[3]) for x in c[1]],
    "highs": lambda c: [highs_scale(c[0], x, c[2], c[3]) for x in c[4]],
}


def run_batch(
    demands: int = 1000, seed: int = 0, rounds: int = 3, highs_demands: int = 100
) -> dict:
    """Per n = 4..64: one random swarm, ``demands`` random demands (make_case's magnitudes);
    ``allocate_optimal_batch`` on all of them, ``allocate_optimal`` on each, and scipy's
    HiGHS on the first ``highs_demands``, interleaved over ``rounds`` rounds (alternating
    order); CPU us per demand (minimum over the rounds) and whether batch == single."""
    out: dict = {}
    answers: dict = {}
    for n in GRID_N:
        rng = np.random.default_rng([seed, n, 7])
        base = make_case(rng, n)
        J, fwd, rev, w = base["J"], base["fwd"], base["rev"], base["w"]
        d = np.empty((demands, 3))
        for k in range(demands):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            q1 = pseudo_inverse(J) @ (u / w)
            reach = uniform_thrust_scale(q1 * 1e12, fwd, rev) * 1e12
            d[k] = u / w * reach * 10.0 ** rng.uniform(-1.0, 2.0)
        sub = d[:highs_demands]
        t = time_interleaved(_BATCH_METHODS, [(J, d, fwd, rev, sub)], rounds=rounds,
                             on_result=lambda name, k, v: answers.__setitem__(name, v))
        b, single = answers["batch"], answers["single"]
        s_single = np.array([r.scale for r in single])
        q_single = np.array([r.thrust_n for r in single])
        lim = float(np.max(np.maximum(fwd, rev)))
        s_lp = np.array(answers["highs"])
        out[n] = {
            "demands": demands,
            "us_batch": float(t["batch"][0] / demands * 1e6),
            "us_single": float(t["single"][0] / demands * 1e6),
            "us_highs": float(t["highs"][0] / len(sub) * 1e6),
            "saturated": float(np.mean(s_single < 1.0 - 1e-9)),
            "vectorised": float(np.mean([p != "single" for p in b.path])),
            "equal_single": bool(
                np.all(np.abs(b.scale - s_single) <= 1e-9 * np.maximum(s_single, 1e-3))
                and np.max(np.abs(b.thrust_n - q_single)) <= 1e-7 * lim
            ),
            "matches_lp": bool(np.all(np.abs(b.scale[: len(sub)] - s_lp)
                                      <= MATCH_RTOL * np.maximum(s_lp, 1e-300))),
        }
    return out


def _method_stats(s: np.ndarray, t: np.ndarray, s_lp: np.ndarray) -> dict:
    """One method's scale factors ``s`` and times ``t`` against the LP's scale ``s_lp``."""
    reach = s_lp >= 1.0 - 1e-12
    rel = np.abs(s - s_lp) / np.maximum(s_lp, 1e-300)
    short = s < s_lp * (1 - MATCH_RTOL)
    return {
        "mean_s": float(np.mean(s)),
        "frac_match": float(np.mean(rel <= MATCH_RTOL)),
        "frac_below": float(np.mean(short)),
        "max_rel_err": float(np.max(rel)),
        # of the cases where the LP meets the whole demand, the share this method does not
        "frac_short_when_reachable": float(np.mean(s[reach] < 1.0 - MATCH_RTOL))
        if reach.any()
        else 0.0,
        # median s / s_LP over the cases where this method falls short
        "median_ratio_when_short": float(np.median(s[short] / s_lp[short]))
        if short.any()
        else 1.0,
        "median_us": float(np.median(t) * 1e6),
        "p99_us": float(np.percentile(t, 99) * 1e6),
    }


def _optimal_sanity(data: list[dict]) -> tuple[float, float, Counter]:
    """The optimal answers themselves: worst limit violation (N), worst relative weighted
    residual |W(Jq - sA)| / |WA|, and how often each branch answered (pops each case's
    ``optimal_result``)."""
    worst_viol = worst_res = 0.0
    paths: Counter = Counter()
    for c in data:
        r = c.pop("optimal_result")
        q = r.thrust_n
        worst_viol = max(worst_viol, float(np.max(q - c["fwd"])), float(np.max(-c["rev"] - q)))
        res = np.linalg.norm(c["w"] * (c["J"] @ q - r.scale * c["A"]))
        worst_res = max(worst_res, float(res / np.linalg.norm(c["w"] * c["A"])))
        paths[r.extra.get("path", "?")] += 1
    return worst_viol, worst_res, paths


def _speed_ratios(t: dict, s_lp: np.ndarray) -> dict:
    """Per-case speed ratios of the references over optimal, overall and by regime."""
    sat = s_lp < 1.0 - 1e-9
    ratios = {"all": ratio_stats(t["highs"], t["optimal"])}
    if sat.any():
        ratios["saturated"] = ratio_stats(t["highs"][sat], t["optimal"][sat])
    if (~sat).any():
        ratios["reachable"] = ratio_stats(t["highs"][~sat], t["optimal"][~sat])
    if highspy:
        ratios["highspy all"] = ratio_stats(t["highspy"], t["optimal"])
        if sat.any():
            ratios["highspy saturated"] = ratio_stats(t["highspy"][sat], t["optimal"][sat])
    return ratios


def _median_us_by_n(t: dict, ns: np.ndarray) -> dict:
    return {
        f"{lo}-{hi}": {m: float(np.median(t[m][(ns >= lo) & (ns <= hi)]) * 1e6) for m in METHODS}
        for lo, hi in ((3, 16), (17, 40), (41, 64))
        if np.any((ns >= lo) & (ns <= hi))
    }


def run(
    cases: int = 10_000,
    seed: int = 0,
    progress: bool = False,
    rounds: int = 3,
    grid_cases: int = 300,
    batch_demands: int = 1000,
) -> dict:
    """Generate ``cases`` random cases, time every method interleaved (``rounds`` rounds per
    case), return the statistics; ``grid_cases`` per n for the n = 4..64 grid (0: none)."""
    rng = np.random.default_rng(seed)
    data = [make_case(rng) for _ in range(cases)]
    t, s = _time_methods(METHODS, data, rounds, "random cases" if progress else None)
    s_lp = s["highs"]
    methods = {m: _method_stats(s[m], t[m], s_lp) for m in METHODS}
    worst_viol, worst_res, paths = _optimal_sanity(data)
    ns = np.array([c["n"] for c in data])
    rel_opt = np.abs(s["optimal"] - s_lp) / np.maximum(s_lp, 1e-300)
    ratios = _speed_ratios(t, s_lp)
    closed = check_closed_form(seed)
    return {
        "cases": cases,
        "seed": seed,
        "rounds": rounds,
        "how_measured": HOW_MEASURED.format(stat="minimum", rounds=rounds),
        "methods": methods,
        "ratios": ratios,
        "speed_ratio_highs_over_optimal": ratios["all"]["p50"],
        "all_optimal_match": bool(np.all(rel_opt <= MATCH_RTOL)),
        "mismatch_indices": np.flatnonzero(rel_opt > MATCH_RTOL).tolist(),
        "optimal_max_limit_violation_n": worst_viol,
        "optimal_max_rel_residual": worst_res,
        "optimal_paths": dict(paths),
        "frac_lp_s_eq_1": float(np.mean(s_lp >= 1.0 - 1e-12)),
        "frac_pinv_within_limits": float(np.mean(s["pinv"] >= 1.0)),
        "median_us_by_n": _median_us_by_n(t, ns),
        "grid": run_grid(grid_cases, seed, rounds, progress) if grid_cases > 0 else {},
        "batch": run_batch(batch_demands, seed, rounds, min(100, batch_demands))
        if batch_demands > 0
        else {},
        "closed_form": closed,
        "closed_form_ok": all(row["ok"] for row in closed),
    }


RATIO_LABELS = {
    "all": "optimal vs scipy HiGHS, all cases",
    "saturated": "optimal vs scipy HiGHS, saturated (LP s < 1)",
    "reachable": "optimal vs scipy HiGHS, LP s = 1",
    "highspy all": "optimal vs highspy, all cases",
    "highspy saturated": "optimal vs highspy, saturated",
}


def _methods_table(res: dict) -> list[str]:
    lines = [
        "| method | mean s | matches LP s (1e-6 rel) | below LP s | short when LP s = 1 "
        "| median s/s_LP when short | max rel s error | median us | p99 us |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in METHODS:
        st = res["methods"][m]
        lines.append(
            f"| {LABELS[m]} | {st['mean_s']:.4f} | {100 * st['frac_match']:.2f} % "
            f"| {100 * st['frac_below']:.2f} % | {100 * st['frac_short_when_reachable']:.2f} % "
            f"| {st['median_ratio_when_short']:.3f} | {st['max_rel_err']:.2e} "
            f"| {st['median_us']:.0f} | {st['p99_us']:.0f} |"
        )
    return lines


def _summary_lines(res: dict) -> list[str]:
    """The speed ratios, the optimal answers' sanity and the times by swarm size."""
    lines = ["", "Speed ratios, per case (t_reference / t_optimal on the same case):", ""]
    for key, st in res["ratios"].items():
        lines.append(f"- {RATIO_LABELS[key]}: **{format_ratio(st)}**")
    lines += [
        "",
        f"- optimal matches the LP on every case: **{res['all_optimal_match']}**"
        + (f" (mismatches: {res['mismatch_indices'][:10]})" if res["mismatch_indices"] else ""),
        f"- optimal: worst limit violation {res['optimal_max_limit_violation_n']:.1e} N, "
        f"worst |W(Jq - sA)|/|WA| {res['optimal_max_rel_residual']:.1e}",
        f"- cases where the LP reaches s = 1: {100 * res['frac_lp_s_eq_1']:.1f} %; "
        f"where plain J+ A fits: {100 * res['frac_pinv_within_limits']:.1f} %",
        "- optimal branches: "
        + ", ".join(f"{k}: {v}" for k, v in sorted(res["optimal_paths"].items())),
        "",
        "Median solve time by swarm size (us):",
        "",
        "| n | " + " | ".join(LABELS[m] for m in METHODS) + " |",
        "|---|" + "---:|" * len(METHODS),
    ]
    for band, row in res["median_us_by_n"].items():
        lines.append(f"| {band} | " + " | ".join(f"{row[m]:.0f}" for m in METHODS) + " |")
    return lines


def _grid_table(grid: dict) -> list[str]:
    has_py = any("vs_highspy" in row for row in grid.values())
    lines = [
        "",
        "### optimal against HiGHS by swarm size and regime",
        "",
        "Ratios per case (t_HiGHS / t_optimal), p10 / p50 / p90; median CPU us per call.",
        "",
        "| n | regime | cases | matches LP | optimal us | scipy HiGHS us | "
        "ratio vs scipy p10 / p50 / p90 |"
        + (" highspy us | ratio vs highspy p10 / p50 / p90 |" if has_py else ""),
        "|---|---|---:|:-:|---:|---:|---|" + ("---:|---|" if has_py else ""),
    ]
    for key, row in grid.items():
        n, reg = key.split("/")
        v = row["vs_highs"]
        line = (
            f"| {n} | {REGIME_LABELS[reg]} | {row['cases']} | "
            f"{'yes' if row['all_match'] else 'NO'} | {row['median_us']['optimal']:.0f} | "
            f"{row['median_us']['highs']:.0f} | "
            f"{v['p10']:.1f} / {v['p50']:.1f} / {v['p90']:.1f} |"
        )
        if has_py:
            w = row["vs_highspy"]
            line += (f" {row['median_us']['highspy']:.0f} | "
                     f"{w['p10']:.1f} / {w['p50']:.1f} / {w['p90']:.1f} |")
        lines.append(line)
    return lines


def _batch_table(batch: dict) -> list[str]:
    lines = [
        "",
        "### Many demands for one swarm (allocate_optimal_batch)",
        "",
        "CPU us per demand, each method's whole set timed as one call, interleaved "
        "(alternating order, minimum of the rounds); scipy HiGHS on the first 100 demands.",
        "",
        "| n | demands | saturated | vectorised | batch us | single-call us | "
        "scipy HiGHS us | single / batch | HiGHS / batch | batch == single | "
        "batch == LP |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|:-:|:-:|",
    ]
    for n, row in batch.items():
        lines.append(
            f"| {n} | {row['demands']} | {100 * row['saturated']:.0f} % | "
            f"{100 * row['vectorised']:.1f} % | {row['us_batch']:.1f} | "
            f"{row['us_single']:.0f} | {row['us_highs']:.0f} | "
            f"{row['us_single'] / row['us_batch']:.1f}x | "
            f"{row['us_highs'] / row['us_batch']:.0f}x | "
            f"{'yes' if row['equal_single'] else 'NO'} | "
            f"{'yes' if row['matches_lp'] else 'NO'} |"
        )
    return lines


def _closed_form_table(rows: list[dict]) -> list[str]:
    lines = [
        "",
        "### Closed-form cases (optimal)",
        "",
        "| case | s expected | s | abs s error | max q error / max limit | ok |",
        "|---|---:|---:|---:|---:|:-:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['name']} | {row['s_expected']:.6f} | {row['s']:.6f} | {row['s_err']:.1e} "
            f"| {row['q_err']:.1e} | {'yes' if row['ok'] else 'NO'} |"
        )
    return lines


def format_report(res: dict) -> str:
    lines = [
        f"## Thrust allocation benchmark ({res['cases']} random cases, seed {res['seed']})",
        "",
        f"Times: {res['how_measured']}.",
        "",
        *_methods_table(res),
        *_summary_lines(res),
    ]
    if res["grid"]:
        lines += _grid_table(res["grid"])
    if res["batch"]:
        lines += _batch_table(res["batch"])
    lines += _closed_form_table(res["closed_form"])
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--grid-cases", type=int, default=300, help="cases per n in the n grid")
    ap.add_argument("--rounds", type=int, default=3, help="timing rounds per case")
    ap.add_argument("--batch-demands", type=int, default=1000,
                    help="demands per swarm in the batched section (0: skip it)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="1000 cases, 100 per n in the grid")
    args = ap.parse_args(argv)
    cases = min(args.cases, 1000) if args.quick else args.cases
    grid = min(args.grid_cases, 100) if args.quick else args.grid_cases
    batch = min(args.batch_demands, 200) if args.quick else args.batch_demands
    t0 = time.perf_counter()
    res = run(cases, args.seed, progress=True, rounds=args.rounds, grid_cases=grid,
              batch_demands=batch)
    print(format_report(res))
    print(f"\n(total {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    ok = res["all_optimal_match"] and res["closed_form_ok"]
    ok = ok and all(row["all_match"] for row in res["grid"].values())
    ok = ok and all(row["equal_single"] and row["matches_lp"] for row in res["batch"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
