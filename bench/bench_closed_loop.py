"""Closed loop: the paper scenario's settle time and overshoot with each allocator.

Also with the global attachment method, and with ArduPilot's throttle slew limit.

    python bench/bench_closed_loop.py [--config configs/paper.toml]

Runs the whole mission in-process once per (allocator, attachment method, throttle slew)
and prints a markdown table; "vs paper" is settle time relative to the paper's allocator
with the paper's attachment climb at the same slew, measured in the same run.
Slew 100 %/s is ArduPilot's MOT_SLEWRATE default; 0 is the paper's model.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from asv_interface.config import load_config  # noqa: E402
from gcs.mission import Mission  # noqa: E402
from gcs.runner import run_mission  # noqa: E402
from gcs.transport_inproc import InProcessTransport  # noqa: E402

ALLOCATORS = ("pinv", "paper", "optimal")


def run(config: Path = ROOT / "configs" / "paper.toml", slews: tuple[float, ...] = (0.0, 100.0),
        max_duration_s: float = 200.0) -> list[dict]:
    base = load_config(config)
    rows = []
    combos = [(slew, name, "paper") for slew in slews for name in ALLOCATORS]
    combos += [(slews[0], name, "global") for name in ALLOCATORS]
    for slew, name, attach in combos:
        if True:
            cfg = replace(base, manipulation=replace(base.manipulation, allocator=name),
                          sim=replace(base.sim, mot_slewrate_pct_per_s=slew),
                          attachment=replace(base.attachment, method=attach),
                          mission=replace(base.mission, max_duration_s=max_duration_s))
            t0 = time.perf_counter()
            s = run_mission(Mission(cfg), InProcessTransport(cfg))
            wall = time.perf_counter() - t0
            m = s["manipulation"]
            err = m["final_error"] or [float("nan")] * 3
            rows.append({"allocator": name, "attachment": attach, "slew_pct_per_s": slew,
                         "success": s["success"],
                         "settle_time_s": m["settle_time_s"], "overshoot_m": m["overshoot_m"],
                         "final_error_m": (err[0] ** 2 + err[1] ** 2) ** 0.5,
                         "saturated_fraction": m["saturated_fraction"], "wall_s": wall})
            print(f"  {name:8s} {attach:6s} slew {slew:5.0f}: {wall:.1f} s", file=sys.stderr)
    return rows


def table(rows: list[dict]) -> str:
    out = ["| allocator | attachment | slew (%/s) | success | settle time (s) | vs paper | "
           "overshoot (m) | final error (m) | saturated | wall (s) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ref = next(x for x in rows if x["allocator"] == "paper" and x["attachment"] == "paper"
                   and x["slew_pct_per_s"] == r["slew_pct_per_s"])
        st, rst = r["settle_time_s"], ref["settle_time_s"]
        ratio = f"{st / rst:.2f}" if st is not None and rst else "-"
        out.append(f"| {r['allocator']} | {r['attachment']} | {r['slew_pct_per_s']:.0f} | "
                   f"{r['success']} | "
                   f"{'-' if st is None else f'{st:.2f}'} | {ratio} | {r['overshoot_m']:.3f} | "
                   f"{r['final_error_m']:.4f} | {r['saturated_fraction']:.2f} | "
                   f"{r['wall_s']:.1f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, default=ROOT / "configs" / "paper.toml")
    args = p.parse_args(argv)
    print(table(run(args.config)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
