"""Benchmark of the attachment pose generator, eq. (5): how much capability V each method
reaches, and how fast.

Methods: ``paper`` (controllers/attachment/ ``generate_attachment_poses``: the gradient
climb from the paper's start, NOTES P6-P10, with the default ``"transfer"`` corner rule),
``strict`` (the same climb with ``corner_rule="strict"``, paper case only), ``global``
(``generate_attachment_poses_global``: the paper climb plus 64 stratified starts, then
coordinate sweeps, re-climbs and kicked restarts around the best, issue 5) and the
brute-force reference ``brute``: the same climb from ``--brute-starts`` (default 2000)
independent uniform random starts (positions uniform on the boundary, thrust angles uniform
in the cone, spread to sigma), best V kept. A method's score is its V as a fraction of the
best V of the brute-force search (the global method can exceed 1).

Cases: the paper's (3 m x 2 m, m = 1000 kg, I_z = 1083 kg m^2, four vessels at (10,-0.1),
(15,0), (13,0.1), (7,0.5), headings pi, pi, pi, pi+0.1; cone 60 deg, sigma 0.5 m), then
random convex hulls: 3..10 points at random angles on an ellipse (semi-axes 1-3 m and
0.35-1 of that), centred on the centroid, a uniform 1000 kg/6 m^2 plate (I_z from the
polygon), 3..12 vessels approaching from a random sector 5-15 m out, cone 30-90 deg,
sigma = min(0.5, 0.25 perimeter / n). Times are per call, in CPU time of the worker process
(bench/timing.py ``cpu_timed``, time.process_time_ns), the methods of one case back to back
in one process; the brute force is timed as a whole. The printed ratios are of V (quality),
not of times.

Cases run in ``--jobs`` worker processes (default 2); CPU time does not count the time a
worker waits for a core, so the times hold on a loaded machine too.

Usage: ``python bench/bench_pose.py [--cases N] [--seed S] [--brute-starts B] [--jobs J]
[--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from controllers.attachment import (  # noqa: E402
    DEFAULT_ACHIEVABLE_CONE_RAD,
    CapabilityMeasure,
    attachment_starts,
    generate_attachment_poses,
    generate_attachment_poses_global,
    generate_attachment_poses_many,
    initial_phantoms,
)
from controllers.hull import ConvexHull  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import cpu_timed  # noqa: E402

GLOBAL_STARTS = 64
BRUTE_STARTS = 2000


# --- cases ---------------------------------------------------------------------------------
def paper_case() -> dict:
    """Section IV's scenario (NOTES P4, P7)."""
    hull = ConvexHull.rectangle(3.0, 2.0)
    cone = DEFAULT_ACHIEVABLE_CONE_RAD
    s0, th0 = initial_phantoms(hull, np.array([[10, -0.1], [15, 0], [13, 0.1], [7, 0.5]]),
                               np.array([np.pi, np.pi, np.pi, np.pi + 0.1]), cone)
    return dict(name="paper", hull=hull, s0=s0, th0=th0, mass=1000.0, inertia=1083.0,
                cone=cone, sigma=0.5)


def polygon_mass_inertia(vertices: np.ndarray, density: float) -> tuple[float, float]:
    """Mass and I_z about the origin of a uniform polygonal plate."""
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * float(np.sum(cross))
    iz = density / 12.0 * float(np.sum(cross * (x * x + x * xn + xn * xn + y * y + y * yn
                                                + yn * yn)))
    return density * area, iz


def random_hull(rng: np.random.Generator, k: int) -> ConvexHull:
    """k points at random angles (>= 0.15 rad apart) on a random ellipse, centroid at 0."""
    a = rng.uniform(1.0, 3.0)
    b = a * rng.uniform(0.35, 1.0)
    rot = rng.uniform(0, 2 * np.pi)
    while True:
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
        if gaps.min() >= 0.15 and gaps.max() < np.pi - 0.05:
            break
    pts = np.column_stack([a * np.cos(ang), b * np.sin(ang)])
    c, s = math.cos(rot), math.sin(rot)
    pts = pts @ np.array([[c, s], [-s, c]])
    x, y = pts[:, 0], pts[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = 0.5 * cross.sum()
    centroid = np.array([np.sum((x + np.roll(x, -1)) * cross),
                         np.sum((y + np.roll(y, -1)) * cross)]) / (6 * area)
    return ConvexHull.from_vertices(pts - centroid)


def random_case(rng: np.random.Generator, index: int, n: int | None = None) -> dict:
    """A random convex hull with 3..12 vessels approaching from one sector (like the paper)."""
    k = int(rng.integers(3, 11))
    hull = random_hull(rng, k)
    n = int(rng.integers(3, 13)) if n is None else n
    mass, inertia = polygon_mass_inertia(hull.vertices_m, 1000.0 / 6.0)
    cone = math.radians(float(rng.uniform(30.0, 90.0)))
    sigma = min(0.5, 0.25 * hull.perimeter_m / n)
    centre = rng.uniform(0, 2 * np.pi)
    bearings = centre + rng.uniform(-0.6, 0.6, n)
    ranges = rng.uniform(5.0, 15.0, n)
    pos = np.column_stack([ranges * np.cos(bearings), ranges * np.sin(bearings)])
    headings = bearings + np.pi + rng.normal(0.0, 0.1, n)
    s0, th0 = initial_phantoms(hull, pos, headings, cone)
    return dict(name=f"random-{index}", hull=hull, s0=s0, th0=th0, mass=mass, inertia=inertia,
                cone=cone, sigma=sigma)


# --- methods -------------------------------------------------------------------------------
def _kwargs(case: dict) -> dict:
    return dict(measure=CapabilityMeasure(), cone_half_angle_rad=case["cone"],
                min_separation_m=case["sigma"])


def brute_force(case: dict, starts: int = BRUTE_STARTS, seed: int = 12345) -> float:
    """Best V of the climb from ``starts`` independent uniform random starts."""
    hull, n = case["hull"], len(case["s0"])
    S, TH = attachment_starts(hull, n, starts, case["cone"], case["sigma"],
                              np.random.default_rng(seed), stratified=False)
    results = generate_attachment_poses_many(hull, S, TH, case["mass"], case["inertia"],
                                             **_kwargs(case))
    return max(r.measure_final for r in results)


def _timed(fn, *args, **kwargs):
    return cpu_timed(fn, *args, **kwargs)


def run_case(case: dict, brute_starts: int = BRUTE_STARTS,
             global_starts: int = GLOBAL_STARTS, seed: int = 0) -> dict:
    hull, args = case["hull"], (case["s0"], case["th0"], case["mass"], case["inertia"])
    row: dict = dict(name=case["name"], vessels=len(case["s0"]), vertices=len(hull.vertices_m),
                     cone_deg=math.degrees(case["cone"]), sigma_m=case["sigma"])
    paper, row["t_paper_s"] = _timed(generate_attachment_poses, hull, *args, **_kwargs(case))
    row["v_start"] = paper.measure_initial
    row["v_paper"] = paper.measure_final
    row["paper_monotone"] = paper.monotone
    if case["name"] == "paper":
        strict, row["t_strict_s"] = _timed(generate_attachment_poses, hull, *args,
                                           corner_rule="strict", **_kwargs(case))
        row["v_strict"] = strict.measure_final
        row["paper_poses"] = paper.poses_body.tolist()
    glob, row["t_global_s"] = _timed(generate_attachment_poses_global, hull, *args,
                                     starts=global_starts, seed=seed, **_kwargs(case))
    row["v_global"] = glob.measure_final
    row["global_climbs"] = glob.starts
    v_brute, row["t_brute_s"] = _timed(brute_force, case, brute_starts)
    row["v_brute"] = v_brute
    row["brute_starts"] = brute_starts
    row["paper_frac"] = row["v_paper"] / v_brute
    row["global_frac"] = row["v_global"] / v_brute
    if "v_strict" in row:
        row["strict_frac"] = row["v_strict"] / v_brute
    return row


def run(cases: int = 10, seed: int = 0, brute_starts: int = BRUTE_STARTS,
        global_starts: int = GLOBAL_STARTS, jobs: int = 1) -> dict:
    """The paper case plus ``cases`` random hulls (``jobs`` worker processes); returns the
    rows and a summary."""
    rng = np.random.default_rng(seed)
    all_cases = [paper_case()]
    for i in range(cases):
        all_cases.append(random_case(rng, i, n=3 + (i * 9) // max(cases - 1, 1)
                                     if cases > 1 else None))
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            rows = list(pool.map(run_case, all_cases, [brute_starts] * len(all_cases),
                                 [global_starts] * len(all_cases), [seed] * len(all_cases)))
    else:
        rows = [run_case(c, brute_starts, global_starts, seed) for c in all_cases]
    gf = np.array([r["global_frac"] for r in rows])
    pf = np.array([r["paper_frac"] for r in rows])
    return dict(
        cases=len(rows), seed=seed, brute_starts=brute_starts, global_starts=global_starts,
        rows=rows,
        global_min_frac=float(gf.min()), global_mean_frac=float(gf.mean()),
        paper_min_frac=float(pf.min()), paper_mean_frac=float(pf.mean()),
        global_all_99=bool(np.all(gf >= 0.99)),
        all_monotone=all(r["paper_monotone"] for r in rows),
        t_paper_mean_s=float(np.mean([r["t_paper_s"] for r in rows])),
        t_global_mean_s=float(np.mean([r["t_global_s"] for r in rows])),
        t_brute_mean_s=float(np.mean([r["t_brute_s"] for r in rows])),
    )


def format_report(res: dict) -> str:
    lines = [
        f"Attachment pose generator, eq. (5): V as a fraction of the best of a brute-force "
        f"search ({res['brute_starts']} uniform random starts); global = paper start + "
        f"{res['global_starts']} stratified starts + coordinate sweeps.",
        "",
        "| case | n | k | cone | V paper climb | V global | V brute | paper/brute | "
        "global/brute | t paper | t global | t brute |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        lines.append(
            f"| {r['name']} | {r['vessels']} | {r['vertices']} | {r['cone_deg']:.0f} | "
            f"{r['v_paper']:.4g} | {r['v_global']:.4g} | {r['v_brute']:.4g} | "
            f"{r['paper_frac']:.3f} | {r['global_frac']:.4f} | {1e3 * r['t_paper_s']:.0f} ms | "
            f"{1e3 * r['t_global_s']:.0f} ms | {r['t_brute_s']:.1f} s |")
    paper = res["rows"][0]
    lines += [
        "",
        f"global/brute: min {res['global_min_frac']:.4f}, mean {res['global_mean_frac']:.4f} "
        f"(all >= 0.99: {res['global_all_99']}); paper climb/brute: min "
        f"{res['paper_min_frac']:.3f}, mean {res['paper_mean_frac']:.3f}; "
        f"every paper climb monotone: {res['all_monotone']}.",
        f"Paper case: V start {paper['v_start']:.4g}, strict corner rule {paper['v_strict']:.4g}"
        f" ({1e3 * paper['t_strict_s']:.0f} ms), transfer rule {paper['v_paper']:.4g} "
        f"({1e3 * paper['t_paper_s']:.0f} ms), global {paper['v_global']:.4g}, "
        f"brute {paper['v_brute']:.4g}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10, help="random hulls besides the paper's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--brute-starts", type=int, default=BRUTE_STARTS)
    ap.add_argument("--global-starts", type=int, default=GLOBAL_STARTS)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (cases run in parallel; default 2)")
    ap.add_argument("--quick", action="store_true", help="3 random hulls, 500 brute starts")
    a = ap.parse_args(argv)
    if a.quick:
        a.cases, a.brute_starts = 3, 500
    t0 = time.perf_counter()
    res = run(a.cases, a.seed, a.brute_starts, a.global_starts, a.jobs)
    print(format_report(res))
    print(f"\n(total {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
