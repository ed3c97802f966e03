"""Pose generation on the large hull (issue 12): the paper climb and the global search on
the 60 m x 40 m barge of ``bench/fleet_scale.py`` (its scenario builder, imported), for
N = 16, 64, 128, 240 vessels, old code against new, interleaved per case.

"old" is the attachment package at a git revision (``--baseline``, default ``89a2712``:
main when this work began), read with ``git show`` into a temporary package
``baseline_attachment`` (imports renamed, the rest of ``controllers`` shared); "new" is
this tree's ``controllers.attachment``. Per N and round, the four calls (old/new x paper/global) run
one after the other, the order alternating between rounds (old first on even rounds, new
first on odd ones); each call runs in a forked child with a CPU-time limit
(``--cpu-limit``, RLIMIT_CPU) and reports its own CPU time (``time.process_time``), so a
call that does not finish is reported as "> limit" and the machine's load does not enter
the numbers. A method's time is the per-case minimum and median over the rounds; the speed
ratio is old / new per round (its spread printed). Also printed: the paper climb's
iterations and whether it converged (not at the iteration cap), and the final measure V of
each method (deterministic, the same every round).

Usage: ``python bench/bench_pose_scale.py [--sizes 16,64,128,240] [--rounds 3]
[--cpu-limit 240] [--baseline REV] [--no-baseline] [--methods paper,global] [--quick]``;
``--quick``: N = 16 and 32, one round, limit 60 s.
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import fleet_scale  # noqa: E402

DEFAULT_SIZES = (16, 64, 128, 240)
BASELINE = "89a2712"  # main when issue 12's pose work started (the old code)
PACKAGE = "controllers/attachment"


# --- the scenario ------------------------------------------------------------------------
def scenario(n: int) -> dict[str, Any]:
    """The barge scenario of ``bench/fleet_scale.py`` for n vessels: hull, mass, inertia,
    cone, sigma, the global method's start count, and the initial phantoms (the object at
    the origin with heading 0, so world = body, NOTES P7)."""
    from controllers.attachment import initial_phantoms

    with tempfile.TemporaryDirectory() as d:
        _, cfg = fleet_scale.load_scenario(n, Path(d))
    poses = np.array([v.start_pose_world for v in cfg.vessels], dtype=float)
    a = cfg.attachment
    s0, th0 = initial_phantoms(cfg.object.hull, poses[:, :2], poses[:, 2],
                               a.achievable_cone_rad)
    return dict(n=n, hull=cfg.object.hull, mass=cfg.object.mass_kg,
                inertia=cfg.object.inertia_kg_m2, cone=a.achievable_cone_rad,
                sigma=a.min_separation_m, starts=a.global_starts,
                max_iterations=a.max_iterations, s0=s0, th0=th0)


# --- old code from git -------------------------------------------------------------------
def load_baseline(revision: str) -> Any:
    """The attachment package at ``revision`` as module ``baseline_attachment`` (None if
    git cannot provide it)."""
    try:
        names = subprocess.run(["git", "-C", str(_ROOT), "ls-tree", "--name-only",
                                f"{revision}:{PACKAGE}"], check=True, capture_output=True,
                               text=True).stdout.split()
        target = Path(tempfile.mkdtemp(prefix="pose_baseline_")) / "baseline_attachment"
        target.mkdir()
        for name in names:
            if not name.endswith(".py"):
                continue
            src = subprocess.run(["git", "-C", str(_ROOT), "show",
                                  f"{revision}:{PACKAGE}/{name}"], check=True,
                                 capture_output=True, text=True).stdout
            (target / name).write_text(src.replace("controllers.attachment",
                                                   "baseline_attachment"))
    except (OSError, subprocess.CalledProcessError):
        return None
    sys.path.insert(0, str(target.parent))
    return importlib.import_module("baseline_attachment")


# --- one timed call in a child with a CPU limit --------------------------------------------
def _call(package: Any, method: str, case: dict[str, Any]) -> dict[str, Any]:
    kw = dict(cone_half_angle_rad=case["cone"], min_separation_m=case["sigma"],
              max_iterations=case["max_iterations"])
    args = (case["hull"], case["s0"], case["th0"], case["mass"], case["inertia"])
    c0 = time.process_time()
    if method == "paper":
        r = package.generate_attachment_poses(*args, **kw)
    else:
        r = package.generate_attachment_poses_global(*args, starts=case["starts"], **kw)
    return dict(cpu_s=time.process_time() - c0, iterations=int(r.iterations),
                converged=bool(r.converged), V=float(r.measure_final), climbs=int(r.starts))


def _child(package: Any, method: str, case: dict[str, Any], limit_s: float,
           conn: Any) -> None:
    used = time.process_time()
    resource.setrlimit(resource.RLIMIT_CPU, (int(used + limit_s) + 1, int(used + limit_s) + 2))
    conn.send(_call(package, method, case))
    conn.close()


def timed_call(package: Any, method: str, case: dict[str, Any],
               limit_s: float) -> dict[str, Any] | None:
    """One call in a forked child limited to ``limit_s`` CPU seconds; None if it did not
    finish within them."""
    ctx = multiprocessing.get_context("fork")
    rx, tx = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(package, method, case, limit_s, tx), daemon=True)
    p.start()
    tx.close()
    out = None
    try:
        out = rx.recv()  # EOF when the child is killed at its CPU limit
    except EOFError:
        out = None
    p.join()
    rx.close()
    if out is not None and out["cpu_s"] > limit_s:
        return None
    return out


# --- the run -----------------------------------------------------------------------------
def run(sizes: tuple[int, ...] = DEFAULT_SIZES, rounds: int = 3, cpu_limit_s: float = 240.0,
        baseline: str | None = BASELINE, say: Any = None,
        methods: tuple[str, ...] = ("paper", "global")) -> dict[str, Any]:
    """Per N: every (version, method) call ``rounds`` times, interleaved (module docstring).
    Returns {"rows": [...], ...}; per row and key "<version>_<method>" the list of results
    (None = did not finish in the CPU limit)."""
    new = importlib.import_module("controllers.attachment")
    versions: dict[str, Any] = {"new": new}
    old = load_baseline(baseline) if baseline else None
    if old is not None:
        versions = {"old": old, "new": new}
    rows = []
    for n in sizes:
        case = scenario(n)
        row: dict[str, Any] = {"n": n, "results": {}}
        for r in range(rounds):
            order = list(versions) if r % 2 == 0 else list(reversed(versions))
            for version in order:
                for method in methods:
                    if say:
                        say(f"N={n} round {r + 1}/{rounds}: {version} {method}")
                    res = timed_call(versions[version], method, case, cpu_limit_s)
                    row["results"].setdefault(f"{version}_{method}", []).append(res)
        rows.append(row)
    return {"rows": rows, "rounds": rounds, "cpu_limit_s": cpu_limit_s,
            "baseline": baseline if old is not None else None, "versions": list(versions),
            "methods": list(methods)}


def _times(results: list[dict[str, Any] | None]) -> tuple[float | None, float | None]:
    t = [x["cpu_s"] for x in results if x is not None]
    if len(t) < len(results) or not t:
        return None, None
    return float(np.min(t)), float(np.median(t))


def _ratios(old: list[dict[str, Any] | None], new: list[dict[str, Any] | None],
            limit: float) -> str:
    """Per-round old / new CPU ratio (p10 / p50 / p90, or ">" bounds when old timed out)."""
    vals, lower = [], False
    for o, w in zip(old, new, strict=True):
        if w is None:
            continue
        lower |= o is None
        vals.append((limit if o is None else o["cpu_s"]) / w["cpu_s"])
    if not vals:
        return "-"
    p10, p50, p90 = np.percentile(vals, [10, 50, 90])
    mark = ">" if lower else ""
    return f"{mark}{p50:.1f}x ({mark}{p10:.1f}-{p90:.1f})"


def _fmt(t: float | None, limit: float) -> str:
    return f"> {limit:.0f}" if t is None else f"{t:.2f}"


def format_report(res: dict[str, Any]) -> str:
    lim = res["cpu_limit_s"]
    how = (f"interleaved per case (order alternating per round), {res['rounds']} rounds, "
           f"CPU time of a forked child per call (limit {lim:.0f} CPU s), per-case min / "
           f"median; ratio = old / new per round, p50 (p10-p90)")
    lines = [f"Pose generation on the 60 m x 40 m barge (bench/fleet_scale.py scenario); "
             f"old = {res['baseline'] or '(none)'}, new = this tree; {how}.", "",
             "| N | method | version | CPU s min | CPU s median | iterations | converged | "
             "climbs | V | speed-up |", "|---:|---|---|---:|---:|---:|:-:|---:|---:|---:|"]
    for row in res["rows"]:
        for method in res.get("methods", ("paper", "global")):
            for version in res["versions"]:
                rs = row["results"][f"{version}_{method}"]
                tmin, tmed = _times(rs)
                done = next((x for x in rs if x is not None), None)
                ratio = ""
                if version == "new" and "old" in res["versions"]:
                    ratio = _ratios(row["results"][f"old_{method}"], rs, lim)
                it = "-" if done is None or method == "global" else str(done["iterations"])
                conv = "-" if done is None or method == "global" else (
                    "yes" if done["converged"] and done["iterations"] < 2000 else "no (cap)")
                lines.append(
                    f"| {row['n']} | {method} | {version} | {_fmt(tmin, lim)} | "
                    f"{_fmt(tmed, lim)} | {it} | {conv} | "
                    f"{'-' if done is None else done['climbs']} | "
                    f"{'-' if done is None else format(done['V'], '.5g')} | {ratio} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cpu-limit", type=float, default=240.0)
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the old code")
    ap.add_argument("--no-baseline", action="store_true", help="time the new code only")
    ap.add_argument("--methods", default="paper,global", help="paper and/or global")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    sizes = tuple(int(x) for x in a.sizes.split(","))
    if a.quick:
        sizes, a.rounds, a.cpu_limit = (16, 32), 1, 60.0
    t0 = time.perf_counter()
    res = run(sizes, a.rounds, a.cpu_limit, None if a.no_baseline else a.baseline,
              say=lambda m: print(f"[{time.perf_counter() - t0:7.1f} s] {m}", file=sys.stderr,
                                  flush=True), methods=tuple(a.methods.split(",")))
    print(format_report(res))
    print(f"\n(total {time.perf_counter() - t0:.1f} s wall)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
