"""Pose generation on the large hull (issue 12): the paper climb and the global search on
the 60 m x 40 m barge of ``bench/fleet_scale.py`` (its scenario builder, imported), for
N = 16, 64, 128, 240 vessels, old code against new, interleaved per case.

"old" is either another checkout of the repository (``--old-tree PATH``, e.g. a git
worktree of main): then every call, old and new, runs in its own fresh interpreter with
``PYTHONPATH`` set to its tree (new: this one); or, without it, the attachment package at
a git revision (``--baseline``, default ``948414b``: main when the third pass began), read
with ``git show`` into a temporary package ``baseline_attachment`` (imports renamed, the
rest of ``controllers`` shared), each call in a forked child. "new" is this tree's
``controllers.attachment``. ``--hulls K`` adds K random large hulls (3-9 vertices on an
ellipse, perimeter about 60-200 m, 24-48 vessels from random bearings, cone 30-90 deg,
sigma = min(0.5, 0.1 P / n); :func:`random_case`) to the barge sizes, for the quality
ratio of the changed large-fleet path (V new / old, printed as a distribution). Per case
and round, the four calls (old/new x paper/global) run one after the other, the order
alternating between rounds (old first on even rounds, new first on odd ones); each call
runs in its own child process with a CPU-time limit (``--cpu-limit``, RLIMIT_CPU) and
reports its own CPU time (``time.process_time``), so a call that does not finish is
reported as "> limit" and the machine's load does not enter the numbers. A method's time
is the per-case minimum and median over the rounds; the speed ratio is old / new per round
(its spread printed). Also printed: the paper climb's iterations and whether it converged
(not at the iteration cap), and the final measure V of each method (deterministic, the
same every round).

Usage: ``python bench/bench_pose_scale.py [--sizes 16,64,128,240] [--hulls 12] [--rounds 3]
[--cpu-limit 240] [--old-tree PATH | --baseline REV | --no-baseline]
[--methods paper,global] [--quick]``;
``--quick``: N = 16 and 32, one round, limit 60 s.
"""

from __future__ import annotations

import argparse
import importlib
import json
import multiprocessing
import os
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
    sys.path.append(str(_ROOT))  # after PYTHONPATH: a worker imports its tree's package
sys.path.insert(0, str(Path(__file__).resolve().parent))

import fleet_scale  # noqa: E402

DEFAULT_SIZES = (16, 64, 128, 240)
BASELINE = "948414b"  # main when issue 12's third pass started (the old code)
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


def random_case(k: int) -> dict[str, Any]:
    """Random large hull number k (deterministic): 3-9 vertices on an ellipse of semi-axes
    4-15 m scaled 2-3.5x, 24-48 vessels 10 m outside it from random bearings heading at
    its centre, cone 30-90 deg, sigma = min(0.5, 0.1 P / n), 500 kg per m^2."""
    from controllers.attachment import initial_phantoms
    from controllers.hull import ConvexHull

    rng = np.random.default_rng(1000 + k)
    m = int(rng.integers(3, 10))
    ang = np.sort(rng.random(m)) * 2 * np.pi
    a, b = rng.uniform(4.0, 15.0, 2) * rng.uniform(2.0, 3.5)
    hull = ConvexHull.from_vertices(np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1))
    n = int(rng.integers(24, 49))
    cone = float(np.radians(rng.uniform(30.0, 90.0)))
    sigma = min(0.5, 0.1 * hull.perimeter_m / n)
    mass = 500.0 * np.pi * a * b
    bearing = rng.random(n) * 2 * np.pi
    start = np.stack([(a + 10) * np.cos(bearing), (b + 10) * np.sin(bearing)], axis=1)
    s0, th0 = initial_phantoms(hull, start, bearing + np.pi, cone)
    return dict(n=n, hull=hull, mass=mass, inertia=mass * (a * a + b * b) / 4.0, cone=cone,
                sigma=sigma, starts=64, max_iterations=2000, s0=s0, th0=th0,
                perimeter=hull.perimeter_m)


def make_case(spec: str) -> dict[str, Any]:
    """"barge:N" (:func:`scenario`) or "hull:K" (:func:`random_case`)."""
    kind, _, arg = spec.partition(":")
    return scenario(int(arg)) if kind == "barge" else random_case(int(arg))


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


def _worker(spec: str, method: str, limit_s: float) -> int:
    """``--worker``: one call in this fresh interpreter (its PYTHONPATH's package)."""
    resource.setrlimit(resource.RLIMIT_CPU, (int(limit_s) + 2, int(limit_s) + 3))
    case = make_case(spec)
    package = importlib.import_module("controllers.attachment")
    out = _call(package, method, case)
    out["package"] = str(package.__file__)
    print(json.dumps(out), flush=True)
    return 0


def tree_call(tree: Path, spec: str, method: str, limit_s: float) -> dict[str, Any] | None:
    """One call in a fresh interpreter with ``PYTHONPATH=tree``; None if it did not finish
    within ``limit_s`` CPU seconds."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", spec,
                        method, str(limit_s)], env=env, cwd=str(tree), capture_output=True,
                       text=True)
    if p.returncode != 0 or not p.stdout.strip():
        return None
    out: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    if not out["package"].startswith(str(Path(tree).resolve())):
        raise RuntimeError(f"{tree}: imported {out['package']}")
    return None if out["cpu_s"] > limit_s else out


# --- the run -----------------------------------------------------------------------------
def run(sizes: tuple[int, ...] = DEFAULT_SIZES, rounds: int = 3, cpu_limit_s: float = 240.0,
        baseline: str | None = BASELINE, say: Any = None,
        methods: tuple[str, ...] = ("paper", "global"), hulls: int = 0,
        old_tree: Path | None = None) -> dict[str, Any]:
    """Per case (the barge at each N, then ``hulls`` random hulls): every (version, method)
    call ``rounds`` times, interleaved (module docstring). Returns {"rows": [...], ...};
    per row and key "<version>_<method>" the list of results (None = did not finish in the
    CPU limit)."""
    specs = [f"barge:{n}" for n in sizes] + [f"hull:{k}" for k in range(hulls)]
    versions: dict[str, Any]
    label: str | None
    if old_tree is not None:
        versions = {"old": Path(old_tree).resolve(), "new": _ROOT}
        label = str(old_tree)
    else:
        versions = {"new": importlib.import_module("controllers.attachment")}
        old = load_baseline(baseline) if baseline else None
        if old is not None:
            versions = {"old": old, "new": versions["new"]}
        label = baseline if old is not None else None
    rows = []
    for spec in specs:
        case = make_case(spec)
        name = (str(case["n"]) if spec.startswith("barge") else
                f"{spec} (n={case['n']}, P={case['perimeter']:.0f} m)")
        row: dict[str, Any] = {"n": name, "results": {}}
        for r in range(rounds):
            order = list(versions) if r % 2 == 0 else list(reversed(versions))
            for version in order:
                for method in methods:
                    if say:
                        say(f"{spec} round {r + 1}/{rounds}: {version} {method}")
                    v = versions[version]
                    res = (tree_call(v, spec, method, cpu_limit_s) if isinstance(v, Path)
                           else timed_call(v, method, case, cpu_limit_s))
                    row["results"].setdefault(f"{version}_{method}", []).append(res)
        rows.append(row)
    return {"rows": rows, "rounds": rounds, "cpu_limit_s": cpu_limit_s, "baseline": label,
            "versions": list(versions), "methods": list(methods)}


def quality(res: dict[str, Any]) -> str:
    """V new / old per method over the cases (min / median / max), and whether global >=
    the paper climb in every case and version."""
    lines = []
    for method in res["methods"]:
        q = []
        for row in res["rows"]:
            o = next((x for x in row["results"].get(f"old_{method}", []) if x), None)
            w = next((x for x in row["results"].get(f"new_{method}", []) if x), None)
            if o and w:
                q.append(w["V"] / o["V"])
        if q:
            lines.append(f"V new / old, {method}: min {min(q):.6f}, median "
                         f"{float(np.median(q)):.6f}, max {max(q):.6f} over {len(q)} cases; "
                         f"per case {', '.join(f'{x:.6f}' for x in q)}")
    if {"paper", "global"} <= set(res["methods"]):
        for version in res["versions"]:
            bad = [row["n"] for row in res["rows"]
                   if (p := next((x for x in row["results"][f"{version}_paper"] if x), None))
                   and (g := next((x for x in row["results"][f"{version}_global"] if x), None))
                   and g["V"] < p["V"]]
            lines.append(f"{version}: global >= paper climb in every finished case: "
                         f"{'yes' if not bad else 'NO ' + ', '.join(bad)}")
    return "\n".join(lines)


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
    lines = [f"Pose generation on the 60 m x 40 m barge (bench/fleet_scale.py scenario) and "
             f"random large hulls; "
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
    ap.add_argument("--hulls", type=int, default=0, help="random large hulls to add")
    ap.add_argument("--old-tree", type=Path, help="checkout of the old code (PYTHONPATH)")
    ap.add_argument("--worker", nargs=3, metavar=("SPEC", "METHOD", "LIMIT"),
                    help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return _worker(a.worker[0], a.worker[1], float(a.worker[2]))
    sizes = tuple(int(x) for x in a.sizes.split(",") if x)
    if a.quick:
        sizes, a.rounds, a.cpu_limit = (16, 32), 1, 60.0
    t0 = time.perf_counter()
    res = run(sizes, a.rounds, a.cpu_limit, None if a.no_baseline else a.baseline,
              say=lambda m: print(f"[{time.perf_counter() - t0:7.1f} s] {m}", file=sys.stderr,
                                  flush=True), methods=tuple(a.methods.split(",")),
              hulls=a.hulls, old_tree=a.old_tree)
    print(format_report(res))
    print()
    print(quality(res))
    print(f"\n(total {time.perf_counter() - t0:.1f} s wall)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
