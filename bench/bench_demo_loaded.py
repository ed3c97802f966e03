"""The demo over MAVLink/UDP while other processes keep every core busy.

Runs ``python -m gcs demo --speedup K`` (the bundled simulator as a child process, the
ground station over UDP on 127.0.0.1) N times while ``--burners`` processes spin, and prints
one row per run (success, why not, latch times in simulation seconds, settle time, wall
time) and the success count::

    python bench/bench_demo_loaded.py                 # 10 runs at speedup 10, 2 burners
    python bench/bench_demo_loaded.py --runs 3 --speedup 5 --config configs/paper.toml

Each run writes into a temporary directory; nothing is left behind (burners and children
are killed on every exit path).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _burn() -> None:  # pragma: no cover - runs in a child process
    while True:
        pass


def run_once(config: Path, speedup: float, out: Path, timeout_s: float) -> dict:
    cmd = [sys.executable, "-m", "gcs", "demo", "--config", str(config), "--speedup",
           str(speedup), "--out", str(out), "--no-figures", "--no-zenoh"]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                              timeout=timeout_s, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        code = proc.returncode
        tail = (proc.stderr or "").strip().splitlines()[-3:]
    except subprocess.TimeoutExpired:
        code, tail = -1, ["timed out"]
    wall = time.monotonic() - t0
    summary: dict = {}
    p = out / "summary.json"
    if p.exists():
        summary = json.loads(p.read_text())
    return {"code": code, "wall_s": wall, "summary": summary, "tail": tail}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--burners", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "paper.toml")
    ap.add_argument("--timeout", type=float, default=300.0, help="wall seconds per run")
    ap.add_argument("--keep-failed", type=Path, default=None,
                    help="copy the log of every failed run into this directory")
    a = ap.parse_args(argv)
    burners = [mp.Process(target=_burn, daemon=True) for _ in range(a.burners)]
    for b in burners:
        b.start()
    ok = 0
    print(f"# demo --speedup {a.speedup:g}, {a.config.name}, {a.burners} busy processes\n")
    print("| run | success | exit | latch times (sim s) | settle (sim s) | wall s | failure |")
    print("|---|---|---|---|---|---|---|")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(a.runs):
                r = run_once(a.config, a.speedup, Path(tmp) / f"run{k}", a.timeout)
                s = r["summary"]
                good = bool(s.get("success")) and r["code"] == 0
                ok += good
                if not good and a.keep_failed is not None:
                    shutil.copytree(Path(tmp) / f"run{k}", a.keep_failed / f"run{k}",
                                    dirs_exist_ok=True)
                eng = s.get("engagement", {})
                lt = ", ".join("-" if x is None else f"{x:.1f}"
                               for x in eng.get("latch_time_s", []))
                st = s.get("manipulation", {}).get("settle_time_s")
                why = (s.get("failure") or ("; ".join(r["tail"]) if not good else "")) or ""
                print(f"| {k + 1} | {'yes' if good else 'no'} | {r['code']} | {lt} | "
                      f"{'-' if st is None else f'{st:.1f}'} | {r['wall_s']:.1f} | "
                      f"{why[:80]} |", flush=True)
    finally:
        for b in burners:
            b.kill()
            b.join()
    print(f"\n{ok}/{a.runs} runs succeeded")
    return 0 if ok == a.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
