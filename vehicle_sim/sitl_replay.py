"""Replay the recorded ArduPilot SITL motorboat experiments through our simulator.

``tests/data/sitl_traces/`` holds five experiments recorded from ArduPilot Rover 4.5.5 SITL
(``--model motorboat``) at 20 Hz, with the commands that were streamed. :func:`replay`
sends the same commands (GUIDED velocity setpoints and MANUAL_CONTROL at 10 Hz, the mode
changes) to a :class:`~vehicle_sim.autopilot.RoverAutopilot` on a
:class:`~vehicle_sim.world.World` holding one SITL-motorboat replica, in-process, restarting
from rest where the recording rebooted the SITL, and samples the simulation at the recorded
times. :func:`key_figures` computes the README's figures from either series, with one
definition for both (t63 interpolated between samples; times from the first row of a
segment; steady = mean of the last 5 s, 10 s for exp 5).
"""

from __future__ import annotations

import csv
import gzip
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.angles import wrap_angle_rad
from vehicle_sim.autopilot import MODE_GUIDED, RoverAutopilot
from vehicle_sim.boat_model import SITL_MOTORBOAT
from vehicle_sim.world import LatchRules, ObjectSpec, VesselSpec, World

DATA_DIR = Path(__file__).resolve().parent.parent / "tests" / "data" / "sitl_traces"
EXPERIMENTS = {
    "exp1": "exp1_guided_speed_steps.csv.gz",
    "exp2": "exp2_guided_heading_steps.csv.gz",
    "exp3": "exp3_guided_stop.csv.gz",
    "exp4": "exp4_manual_throttle_steps.csv.gz",
    "exp5": "exp5_manual_steering.csv.gz",
}
COLUMNS = ("t_s", "mode", "vx_cmd", "vy_cmd", "z_cmd", "y_cmd", "x_east_m", "y_north_m",
           "speed_mps", "heading_deg", "yaw_rate_dps", "servo1_us", "servo3_us", "v_fwd_mps")
COMMAND_PERIOD_S = 0.1  # the recording streamed commands at 10 Hz
#: from sending a command to its effect in the SITL (MAVLink handling, the next 50 Hz
#: control loop, the servo output reaching the physics): about two autopilot loops; the
#: one value that fits the GUIDED and the MANUAL step timings of the recording together
COMMAND_LATENCY_S = 0.04
RUN_GAP_S = 1.0  # a jump in t_s this large is a cut-out SITL reboot: restart from rest


def sitl_motorboat_spec(name: str = "sitl", pose: tuple[float, float, float] = (0, 0, 0),
                        gripper: str = "sensing") -> VesselSpec:
    """A vessel that is the SITL motorboat: 2 kg, 50 N both ways (0.1 N/us), drag 0.5 u^2
    (10 m/s top speed), turning circle 1.8 m at 35 deg rudder (L = 0.9 sin 35 / 2), sway
    undamped, CRUISE_SPEED 5 m/s at CRUISE_THROTTLE 30 %."""
    h = SITL_MOTORBOAT
    return VesselSpec(
        name, np.array(pose, float), h.forward_thrust_n, h.reverse_thrust_n,
        length_L_m=h.turn_radius_full_m * math.sin(h.rudder_max_rad) / 2.0,
        max_rudder_rad=h.rudder_max_rad, max_speed_mps=5.0, model="ardupilot",
        gripper=gripper, hull_mass_kg=h.mass_kg, top_speed_mps=h.top_speed_mps,
        sway_damping_per_s=h.sway_damping_per_s, turn_radius_full_m=h.turn_radius_full_m,
        cruise_throttle_pct=30.0)


@dataclass
class Trace:
    """Columns as float arrays (NaN = empty cell) plus the segment labels."""

    cols: dict[str, np.ndarray]
    seg: list[str]

    def __len__(self) -> int:
        return len(self.seg)

    def __getitem__(self, k: str) -> np.ndarray:
        return self.cols[k]


def _f(s: str) -> float:
    return float(s) if s != "" else math.nan


def load_trace(exp: str, data_dir: Path = DATA_DIR) -> Trace:
    """One recorded experiment ("exp1" ... "exp5")."""
    path = data_dir / EXPERIMENTS[exp]
    with gzip.open(path, "rt", newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = {c: np.array([_f(r.get(c, "")) for r in rows]) for c in COLUMNS}
    return Trace(cols, [r["seg"] for r in rows])


@dataclass
class _Sim:
    world: World
    ap: RoverAutopilot
    t0: float  # recording time of sim time 0
    next_cmd_s: float = 0.0
    last: dict[str, float] = field(default_factory=dict)


def _start_run(rec: Trace, k: int, dt_s: float) -> _Sim:
    hdg = float(rec["heading_deg"][k])
    pose = (float(rec["x_east_m"][k]), float(rec["y_north_m"][k]),
            math.radians(90.0 - hdg))
    obj = ObjectSpec(_far_hull(), 1000.0, 1000.0, 0.25, 0.25,
                     start_pose_world=np.array([1e4, 1e4, 0.0]))
    world = World([sitl_motorboat_spec(pose=pose)], obj, LatchRules())
    ap = RoverAutopilot(world, 0, sysid=1, startup_delay_s=0.0,
                        params={"FS_GCS_ENABLE": 0.0, "MOT_SLEWRATE": 100.0})
    ap.command_arm(True, True, 0.0)
    return _Sim(world, ap, float(rec["t_s"][k]))


def _far_hull():  # an object far away: these runs are open water
    from controllers.hull import ConvexHull
    return ConvexHull.rectangle(1.0, 1.0)


def _command(rec: Trace, k: int) -> tuple[int, int, int, float, float]:
    z, y = rec["z_cmd"][k], rec["y_cmd"][k]
    return (int(rec["mode"][k]), int(0 if math.isnan(z) else z), int(0 if math.isnan(y) else y),
            float(rec["vx_cmd"][k]), float(rec["vy_cmd"][k]))


def _send(sim: _Sim, cmd: tuple[int, int, int, float, float]) -> None:
    ap, now = sim.ap, sim.world.time_s
    mode, z, y, vx, vy = cmd
    if ap.mode != mode:
        ap.command_set_mode(mode, now)
    sim.next_cmd_s = now + COMMAND_PERIOD_S
    ap.manual_control(z, y, 255, now)
    if mode == MODE_GUIDED and not (math.isnan(vx) or math.isnan(vy)):
        ap.guided_velocity_ned(vx, vy, now)


def _advance(sim: _Sim, until_s: float, cmd: tuple[int, int, int, float, float],
             dt_s: float) -> None:
    """Step to ``until_s`` (sim time), repeating the command at 10 Hz as the recording did."""
    w, ap = sim.world, sim.ap
    while w.time_s < until_s - 1e-9:
        if w.time_s >= sim.next_cmd_s - 1e-9:
            _send(sim, cmd)
        ap.tick(w.time_s)
        w.step(dt_s)


def _runs(t_rec: np.ndarray) -> list[tuple[int, int]]:
    """(first, end) rows of each run between the cut-out SITL reboots."""
    cuts = [0] + [k for k in range(1, len(t_rec)) if t_rec[k] - t_rec[k - 1] > RUN_GAP_S]
    return list(zip(cuts, cuts[1:] + [len(t_rec)], strict=True))


def replay(rec: Trace, dt_s: float = 0.01, latency_s: float = COMMAND_LATENCY_S) -> Trace:
    """The recorded command sequence through the simulator; samples at the recorded times.

    A command that changes between two rows was sent somewhere between them (the first row
    after a command is where the recording's times start): it takes effect at the midpoint
    plus ``latency_s`` (the way from the ground station to the SITL's physics)."""
    n = len(rec)
    out = {c: np.full(n, math.nan) for c in COLUMNS}
    t_rec = rec["t_s"]
    for a, b in _runs(t_rec):
        sim = _start_run(rec, a, dt_s)
        cmd = _command(rec, a)
        _send(sim, cmd)
        # command changes (sim time, command), in order
        events: list[tuple[float, tuple[int, int, int, float, float]]] = []
        prev = cmd
        for k in range(a + 1, b):
            new = _command(rec, k)
            if not _same(new, prev):
                events.append((0.5 * (t_rec[k - 1] + t_rec[k]) - sim.t0 + latency_s, new))
                prev = new
        e = 0
        for k in range(a, b):
            t_k = t_rec[k] - sim.t0
            while e < len(events) and events[e][0] <= t_k + 1e-9:
                _advance(sim, events[e][0], cmd, dt_s)
                cmd = events[e][1]
                _send(sim, cmd)
                e += 1
            _advance(sim, t_k, cmd, dt_s)
            _sample(sim, rec, k, out)
    return Trace(out, list(rec.seg))


def _same(c1: tuple, c2: tuple) -> bool:
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for x, y in zip(c1, c2, strict=True))


def _sample(sim: _Sim, rec: Trace, k: int, out: dict[str, np.ndarray]) -> None:
    w, ap = sim.world, sim.ap
    t_rec = rec["t_s"]
    pose = w.vessel_pose(0)
    vel = w.vessel_velocity(0)
    u, _v, r = w.vessel_body_velocity(0)
    s1, s3 = ap.servo_outputs()
    out["t_s"][k] = t_rec[k]
    out["mode"][k] = ap.mode
    out["x_east_m"][k] = pose[0]
    out["y_north_m"][k] = pose[1]
    out["speed_mps"][k] = math.hypot(vel[0], vel[1])
    out["heading_deg"][k] = (90.0 - math.degrees(pose[2])) % 360.0
    out["yaw_rate_dps"][k] = -math.degrees(r)
    out["servo1_us"][k] = s1
    out["servo3_us"][k] = s3
    out["v_fwd_mps"][k] = u
    for c in ("vx_cmd", "vy_cmd", "z_cmd", "y_cmd"):
        out[c][k] = rec[c][k]


# --- key figures (README definitions, one implementation for recorded and simulated) -------
def _segments(tr: Trace) -> dict[str, tuple[int, int]]:
    """label -> (first row, end row) of its last occurrence."""
    out: dict[str, tuple[int, int]] = {}
    start = 0
    for k in range(1, len(tr) + 1):
        if k == len(tr) or tr.seg[k] != tr.seg[start]:
            out[tr.seg[start]] = (start, k)
            start = k
    return out


def _t_cross(t: np.ndarray, y: np.ndarray, level: float, rising: bool) -> float:
    """First time (linear interpolation) y reaches level."""
    for k in range(len(y)):
        hit = y[k] >= level if rising else y[k] <= level
        if hit:
            if k == 0:
                return float(t[0])
            y0, y1 = y[k - 1], y[k]
            f = 0.0 if y1 == y0 else (level - y0) / (y1 - y0)
            return float(t[k - 1] + f * (t[k] - t[k - 1]))
    return math.nan


def _t_within(t: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    outside = np.nonzero((y < lo) | (y > hi))[0]
    if len(outside) == 0:
        return 0.0
    k = int(outside[-1]) + 1
    return float(t[min(k, len(t) - 1)])


def _step(t: np.ndarray, y: np.ndarray, y0: float, steady_s: float) -> dict[str, float]:
    steady = float(np.mean(y[t >= t[-1] - steady_s]))
    rising = steady >= y0
    peak = float(np.max(y) if rising else np.min(y))
    return {
        "start": y0,
        "steady": steady,
        "peak": peak,
        "overshoot_pct": 100.0 * (peak - steady) / steady if steady != 0 else math.nan,
        "t63_s": _t_cross(t, y, y0 + 0.63 * (steady - y0), rising),
        "t_within5pct_s": _t_within(t, y, steady - 0.05 * abs(steady),
                                    steady + 0.05 * abs(steady)),
    }


def _wrap180(a: float) -> float:
    return math.degrees(wrap_angle_rad(math.radians(a)))


Figures = list[dict[str, float | str]]


def _seg_t(tr: Trace, a: int, b: int) -> np.ndarray:
    """The segment's times from its own start."""
    return tr["t_s"][a:b] - tr["t_s"][a]


def _exp1_figures(tr: Trace, segs: dict[str, tuple[int, int]]) -> Figures:
    """Speed steps and the stop after each."""
    res: Figures = []
    for v in ("0.5", "1.0", "1.5", "2.0", "3.0"):
        a, b = segs[f"v{v}"]
        f = _step(_seg_t(tr, a, b), tr["speed_mps"][a:b], float(tr["speed_mps"][a - 1]), 5.0)
        za, zb = segs[f"v{v}_zero"]
        tz = _seg_t(tr, za, zb)
        below = np.nonzero(tr["speed_mps"][za:zb] < 0.1)[0]
        p0 = np.array([tr["x_east_m"][za - 1], tr["y_north_m"][za - 1]])
        p1 = np.array([tr["x_east_m"][zb - 1], tr["y_north_m"][zb - 1]])
        res.append({"step": f"v{v}", "v_cmd": float(v), **f,
                    "zero_t_below_0p1_s": float(tz[below[0]]) if len(below) else math.nan,
                    "zero_stop_dist_m": float(np.linalg.norm(p1 - p0)),
                    "zero_peak_reverse_mps": float(np.min(tr["v_fwd_mps"][za:zb])),
                    "zero_heading_change_deg": _wrap180(float(
                        tr["heading_deg"][zb - 1] - tr["heading_deg"][za - 1]))})
    return res


def _exp2_figures(tr: Trace, segs: dict[str, tuple[int, int]]) -> Figures:
    """Heading steps."""
    res: Figures = []
    for step in ("dh+45", "dh+90", "dh+180"):
        a, b = segs[step]
        t = _seg_t(tr, a, b)
        h = np.degrees(np.unwrap(np.radians(tr["heading_deg"][a - 1:b])))
        before = float(h[0])
        ch = h[1:] - before
        f = _step(t, np.abs(ch), 0.0, 5.0)
        turn = float(np.mean(ch[t >= t[-1] - 5.0]))
        res.append({"step": step, "turn_deg": turn, "t63_s": f["t63_s"],
                    "t_within5deg_s": _t_within(t, np.abs(ch), abs(turn) - 5, abs(turn) + 5),
                    "overshoot_deg": f["peak"] - abs(turn),
                    "peak_yaw_rate_dps": float(tr["yaw_rate_dps"][a:b][
                        np.argmax(np.abs(tr["yaw_rate_dps"][a:b]))]),
                    "min_speed": float(np.min(tr["speed_mps"][a:b]))})
    return res


def _exp3_figures(tr: Trace, segs: dict[str, tuple[int, int]]) -> Figures:
    """The three ways of stopping, judged 20 s on."""
    res: Figures = []
    for method in ("a_zero", "b_hold", "c_timeout"):
        a, b = segs[f"stop_{method}"]
        t = _seg_t(tr, a, b)
        k20 = a + int(np.searchsorted(t, 20.0))
        k20 = min(k20, b - 1)
        hdg = math.radians(float(tr["heading_deg"][a - 1]))
        p0 = np.array([tr["x_east_m"][a - 1], tr["y_north_m"][a - 1]])
        d = np.stack([tr["x_east_m"][a:k20 + 1], tr["y_north_m"][a:k20 + 1]], 1) - p0
        along = d[-1, 0] * math.sin(hdg) + d[-1, 1] * math.cos(hdg)
        cross = d[-1, 0] * math.cos(hdg) - d[-1, 1] * math.sin(hdg)
        below = np.nonzero(tr["speed_mps"][a:b] < 0.1)[0]
        res.append({"method": method,
                    "t_below_0p1_s": float(t[below[0]]) if len(below) else math.nan,
                    "along_m": float(along), "cross_m": float(cross),
                    "dist_m": float(np.hypot(along, cross)),
                    "max_dist_m": float(np.max(np.linalg.norm(d, axis=1))),
                    "heading_change_deg": _wrap180(float(tr["heading_deg"][k20]
                                                         - tr["heading_deg"][a - 1])),
                    "speed_at_20s": float(tr["speed_mps"][k20]),
                    "peak_reverse_mps": float(np.min(tr["v_fwd_mps"][a:k20 + 1]))})
    return res


def _exp4_figures(tr: Trace, segs: dict[str, tuple[int, int]]) -> Figures:
    """Throttle (servo 3) steps and the coast after each."""
    res: Figures = []
    for z in ("200", "400", "600", "800", "1000", "-500", "-1000"):
        a, b = segs[f"z{z}"]
        t = _seg_t(tr, a, b)
        f = _step(t, tr["v_fwd_mps"][a:b], float(tr["v_fwd_mps"][a - 1]), 5.0)
        za, zb = segs[f"z{z}_zero"]
        p0 = np.array([tr["x_east_m"][za - 1], tr["y_north_m"][za - 1]])
        p1 = np.array([tr["x_east_m"][zb - 1], tr["y_north_m"][zb - 1]])
        res.append({"step": f"z{z}", "z": int(z), **f,
                    "steady_servo3": float(np.mean(tr["servo3_us"][a:b][t >= t[-1] - 5])),
                    "coast_speed_after_15s": float(tr["speed_mps"][zb - 1]),
                    "coast_dist_m": float(np.linalg.norm(p1 - p0))})
    return res


def _exp5_figures(tr: Trace, segs: dict[str, tuple[int, int]]) -> Figures:
    """Steering (servo 1) steps."""
    res: Figures = []
    for y in ("+500", "-500", "+1000", "-1000"):
        a, b = segs[f"y{y}"]
        t = _seg_t(tr, a, b)
        f = _step(t, tr["yaw_rate_dps"][a:b], float(tr["yaw_rate_dps"][a - 1]), 10.0)
        res.append({"step": f"y{y}", "steady_yaw_rate_dps": f["steady"],
                    "t63_s": f["t63_s"], "peak_yaw_rate_dps": f["peak"],
                    "steady_servo1": float(np.mean(tr["servo1_us"][a:b][t >= t[-1] - 10])),
                    "steady_speed": float(np.mean(tr["speed_mps"][a:b][t >= t[-1] - 10]))})
    return res


_FIGURES = {"exp1": _exp1_figures, "exp2": _exp2_figures, "exp3": _exp3_figures,
            "exp4": _exp4_figures, "exp5": _exp5_figures}


def key_figures(tr: Trace, exp: str) -> Figures:
    """The README's key figures of one experiment, one dict per step / method."""
    segs = _segments(tr)
    figures = _FIGURES.get(exp)
    if figures is None:
        raise ValueError(exp)
    return figures(tr, segs)
