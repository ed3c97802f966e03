"""Recorded ArduPilot SITL motorboat vs our simulator: one PNG per experiment + a table.

    python bench/plot_sitl_comparison.py [--out docs/img]

Replays every experiment in ``tests/data/sitl_traces/`` through the simulator's realistic
model (the SITL-motorboat replica, in-process), writes ``sitl_expN.png`` (speed, heading /
yaw rate, servo1 and servo3 against time, recorded vs simulated), prints the key figures
side by side as a Markdown table, and the GUIDED speed-step figures of our own vessels
(configs/paper.toml's and configs/ardupilot_boats.example.toml's hulls) next to SITL's.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from asv_interface.config import load_config  # noqa: E402
from controllers.hull import ConvexHull  # noqa: E402
from vehicle_sim.autopilot import MODE_GUIDED, RoverAutopilot  # noqa: E402
from vehicle_sim.scenario import vessel_specs  # noqa: E402
from vehicle_sim.sitl_replay import (  # noqa: E402
    EXPERIMENTS,
    key_figures,
    load_trace,
    replay,
    sitl_motorboat_spec,
)
from vehicle_sim.world import LatchRules, ObjectSpec, VesselSpec, World  # noqa: E402

TITLES = {
    "exp1": "GUIDED speed steps 0.5-3 m/s, each followed by a (0, 0) setpoint",
    "exp2": "GUIDED heading steps +45, +90, +180 deg at 1 m/s, then (0, 0)",
    "exp3": "Stopping from 1.5 m/s: (a) (0, 0) setpoint, (b) HOLD, (c) setpoint timeout",
    "exp4": "MANUAL throttle steps z = 200 ... 1000, -500, -1000, then z = 0",
    "exp5": "MANUAL steering steps at z = 600: y = +-500, +-1000",
}


def _concat_time(t: np.ndarray) -> np.ndarray:
    """The recording cuts reboots out (t jumps): plot runs back to back with 1 s gaps."""
    out = t.copy()
    shift = 0.0
    for k in range(1, len(t)):
        gap = t[k] - t[k - 1]
        if gap > 1.0:
            shift += gap - 1.0
        out[k] = t[k] - shift
    return out


def plot(exp: str, rec, sim, out_dir: Path) -> Path:
    t = _concat_time(rec["t_s"])
    fig, axes = plt.subplots(4, 1, figsize=(13, 10), sharex=True)
    second = "yaw_rate_dps" if exp == "exp5" else "heading_deg"
    panels = [("speed_mps" if exp not in ("exp4",) else "v_fwd_mps",
               "speed m/s" if exp != "exp4" else "speed ahead m/s"),
              (second, "yaw rate deg/s (cw +)" if exp == "exp5" else "heading deg (-180..180)"),
              ("servo1_us", "servo1 (steering) us"), ("servo3_us", "servo3 (throttle) us")]
    for ax, (col, label) in zip(axes, panels, strict=True):
        yr, ys = rec[col], sim[col]
        if col == "heading_deg":  # -180..180: the turns toward 000 do not jump at 360
            yr, ys = (yr + 180.0) % 360.0 - 180.0, (ys + 180.0) % 360.0 - 180.0
        ax.plot(t, yr, color="k", lw=1.0, label="ArduPilot 4.5.5 SITL (recorded)")
        ax.plot(t, ys, color="tab:orange", lw=1.0, ls="--", label="simulator (replayed)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if exp == "exp1":
        axes[0].plot(t, np.hypot(rec["vx_cmd"], rec["vy_cmd"]), color="tab:blue", lw=0.8,
                     alpha=0.6, label="setpoint |v|")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time s (reboots between runs cut out)")
    fig.suptitle(f"{exp}: {TITLES[exp]}")
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"sitl_{exp}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _fmt(x) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def table(exp: str, fr: list[dict], fs: list[dict]) -> str:
    keys = [k for k in fr[0] if not isinstance(fr[0][k], str) and k not in ("v_cmd", "z",
                                                                            "start")]
    head = "| " + " | ".join(["step"] + keys) + " |"
    lines = [head, "|" + "---|" * (len(keys) + 1)]
    for a, b in zip(fr, fs, strict=True):
        name = a.get("step", a.get("method"))
        cells = [f"{_fmt(a[k])} / {_fmt(b[k])}" for k in keys]
        lines.append("| " + " | ".join([str(name)] + cells) + " |")
    return "\n".join(lines)


def speed_steps(spec: VesselSpec, speeds=(0.5, 1.0, 1.5, 2.0)) -> list[tuple[float, float, float]]:
    """(v, overshoot %, t63 s) of GUIDED speed steps from rest for one vessel."""
    from vehicle_sim.sitl_replay import _step

    out = []
    for v in speeds:
        if v > spec.max_speed_mps + 1e-9:
            out.append((v, math.nan, math.nan))
            continue
        obj = ObjectSpec(ConvexHull.rectangle(1, 1), 1000.0, 1000.0, 0.25, 0.25,
                         start_pose_world=np.array([1e4, 1e4, 0.0]))
        s = VesselSpec(**{**spec.__dict__, "start_pose_world": np.array([0.0, 0.0, 0.0]),
                          "model": "ardupilot"})
        w = World([s], obj, LatchRules())
        ap = RoverAutopilot(w, 0, sysid=1, startup_delay_s=0.0,
                            params={"FS_GCS_ENABLE": 0.0, "MOT_SLEWRATE": 100.0})
        ap.command_arm(True, True, 0.0)
        ap.command_set_mode(MODE_GUIDED, 0.0)
        ts, ys, nxt = [], [], 0.0
        while w.time_s < 20.0:
            if w.time_s >= nxt - 1e-9:
                ap.guided_velocity_ned(0.0, v, w.time_s)
                nxt += 0.1
            ap.tick(w.time_s)
            w.step(0.02)
            ts.append(w.time_s)
            ys.append(float(np.hypot(*w.vessel_velocity(0))))
        f = _step(np.array(ts), np.array(ys), 0.0, 5.0)
        out.append((v, f["overshoot_pct"], f["t63_s"]))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img"))
    args = ap.parse_args()
    for exp in EXPERIMENTS:
        rec = load_trace(exp)
        sim = replay(rec, dt_s=0.02)
        path = plot(exp, rec, sim, Path(args.out))
        print(f"\n### {exp} (recorded / simulated) -> {path.relative_to(ROOT)}\n")
        print(table(exp, key_figures(rec, exp), key_figures(sim, exp)))
    print("\n### GUIDED speed steps from rest: overshoot % / t63 s\n")
    boats = [("SITL motorboat", sitl_motorboat_spec())]
    for cfg_path in ("configs/paper.toml", "configs/ardupilot_boats.example.toml"):
        specs = vessel_specs(load_config(ROOT / cfg_path))
        seen = set()
        for s in specs:
            key = (s.forward_thrust_limit_n, s.max_speed_mps, s.length_L_m)
            if key not in seen:
                seen.add(key)
                boats.append((f"{cfg_path} {s.name}", s))
    print("| vessel | CRUISE_THROTTLE % | 0.5 m/s | 1.0 m/s | 1.5 m/s | 2.0 m/s |")
    print("|---|---|---|---|---|---|")
    for name, s in boats:
        cells = [f"{o:.0f} % / {t:.2f} s" if not math.isnan(o) else "-"
                 for _v, o, t in speed_steps(s)]
        print(f"| {name} | {s.cruise_throttle:.0f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
