"""Fleet-scale benchmark (issue 12): the ground station against the bundled simulator over
MAVLink/UDP on 127.0.0.1 with N vessels, at the mission's 20 Hz control rate.

Scenario per N: the issue's barge (60 m x 40 m, 50 t, I_z of a uniform plate) at the
origin, N vessels on two rings 12 m and 24 m outside its sides (evenly spread along each
ring, bows toward the centre with a small deterministic twist so J is never singular),
ArduPilot-model boats (500 / 300 N), sysids 1..N, the tracker on sysid 254.

Per N the benchmark

1. plans in-process (each step in a child process with a time limit, so a planner that does
   not finish is reported, not waited for): the pose generator's ``paper`` climb, its
   ``global`` search, and the docking plan (``start_engagement``) from the paper plan;
2. starts the simulator (``python -m vehicle_sim --base-port 0``), connects a
   :class:`gcs.transport_mavlink.MavlinkFleetTransport` and, once every link has a pose,
   runs the ground station's control loop at 20 Hz (wall, speedup 1) for ``--seconds`` of
   *engagement* (each tick: ``observe`` -> the mission's own ``_phase_engage`` tick with
   its geometry monitor -> ``apply``; the boats are not armed, so they stay put while every
   setpoint still crosses the wire) and ``--seconds`` of *manipulation* (each tick:
   ``observe`` -> geometry monitor -> PD demand (eq. 7) -> the configured allocator ->
   one MANUAL_CONTROL per vessel -> ``apply``). When the docking plan did not finish in
   time the engagement ticks use the paper's eq. (6) instead (marked ``eq6``).

Printed per N: achieved control rate, p50 / p99 tick time (observe to apply, wall), missed
deadlines (a tick that ends after the next tick was due), messages in / out per second,
telemetry delivered / requested (GLOBAL_POSITION_INT + ATTITUDE at ``gcs.telemetry_hz``),
GCS CPU per message (process CPU of this process, all threads, over messages in + out) and,
measured in the same run, the floor: raw pymavlink encode + UDP send + recv + decode of one
GLOBAL_POSITION_INT over a loopback socket pair, CPU per message (measured before the
simulator starts and again after it stops; the lower is the floor). Planning times are CPU
seconds of the child process. Per tick, the ticking thread's CPU time
(``time.thread_time``) and the tick's time off the CPU (wall - CPU: waiting for a core,
or for the interpreter lock). The simulator's own count (its ``STATS`` line at exit): of
every stream the ground station asked for, messages sent / requested over its whole run,
in sim time and in wall time.

Usage: ``python bench/fleet_scale.py [--sizes 4,16,64,128,240] [--seconds 60]
[--plan-timeout 120] [--sim-cpu-policy batch|normal] [--quick]``; ``--quick``: N = 4, 2 s
each, for the smoke test.
"""

from __future__ import annotations

import argparse
import gc
import math
import multiprocessing
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from controllers.hull import ConvexHull  # noqa: E402
from vehicle_sim.cpu_policy import CPU_POLICIES  # noqa: E402

BARGE_LENGTH_M = 60.0
BARGE_WIDTH_M = 40.0
BARGE_MASS_KG = 50_000.0
RING_OFFSETS_M = (12.0, 24.0)
TRACKER_SYSID = 254
CONTROL_PERIOD_S = 0.05
DEFAULT_SIZES = (4, 16, 64, 128, 240)


# --- scenario ------------------------------------------------------------------------------
def barge_hull() -> ConvexHull:
    return ConvexHull.rectangle(BARGE_LENGTH_M, BARGE_WIDTH_M)


def start_poses(n: int) -> np.ndarray:
    """(n, 3) start poses on two rings around the barge, bows toward its centre.

    >>> p = start_poses(240)
    >>> p.shape, bool(np.min(barge_hull().signed_distance_m(p[:, :2])) > 11.0)
    ((240, 3), True)
    >>> d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=2) + np.eye(240) * 1e9
    >>> bool(d.min() > 2.0)
    True
    """
    rings = [n - n // 2, n // 2] if n >= 8 else [n, 0]
    out = []
    for ring, (count, off) in enumerate(zip(rings, RING_OFFSETS_M, strict=True)):
        if count == 0:
            continue
        a, b = BARGE_LENGTH_M / 2 + off, BARGE_WIDTH_M / 2 + off
        corners = np.array([[a, -b], [a, b], [-a, b], [-a, -b]])
        ring_hull = ConvexHull(corners)
        shift = 0.5 * ring  # the outer ring half a slot along: no boat behind another
        for k in range(count):
            s = (k + shift) / count * ring_hull.perimeter_m
            p = ring_hull.point_at(s)
            heading = math.atan2(-p[1], -p[0]) + 0.05 * math.sin(1.7 * k + ring)
            out.append([p[0], p[1], heading])
    return np.array(out)


def config_toml(n: int) -> str:
    """The mission TOML of the N-vessel scenario (validated by asv_interface.config on load)."""
    a, b = BARGE_LENGTH_M / 2, BARGE_WIDTH_M / 2
    iz = BARGE_MASS_KG * (BARGE_LENGTH_M**2 + BARGE_WIDTH_M**2) / 12.0
    lines = [
        f'name = "fleet-scale-{n}"',
        "[mission]",
        'waypoints = [{ position_m = [-5.0, -10.0], heading_deg = 10.0 }]',
        f"control_period_s = {CONTROL_PERIOD_S}",
        "max_duration_s = 3600.0",
        "[object]",
        f"hull_vertices_m = [[{a}, {-b}], [{a}, {b}], [{-a}, {b}], [{-a}, {-b}]]",
        f"mass_kg = {BARGE_MASS_KG}",
        f"inertia_kg_m2 = {iz}",
        "damping_linear_per_s = 0.25",
        "damping_angular_per_s = 0.25",
        "start_position_m = [0.0, 0.0]",
        "start_heading_deg = 0.0",
        f"tracker_sysid = {TRACKER_SYSID}",
        "[attachment]",
        'method = "paper"',
        "achievable_cone_deg = 60.0",
        "min_separation_m = 0.5",
        "[engagement]",
        'method = "docking"',
        "timeout_s = 3000.0",
        "[manipulation]",
        'allocator = "paper"',
        "K_p = 1.0", "K_v = 2.0", "K_ptheta = 1.0", "K_vtheta = 2.0",
        "[sim]",
        "geodetic_origin = [38.9786, -76.4800, 0.0]",
        'host = "127.0.0.1"',
        "base_port = 0",
        "startup_delay_s = 0.0",
        'vessel_model = "ardupilot"',
        "[gcs]",
        "sysid = 255",
        "compid = 190",
        "[bus]",
        "enabled = false",
    ]
    for i, (x, y, th) in enumerate(start_poses(n)):
        lines += [
            "[[vessels]]",
            f'name = "asv{i + 1}"',
            f"sysid = {i + 1}",
            f"start_position_m = [{x:.4f}, {y:.4f}]",
            f"start_heading_rad = {th:.6f}",
            "forward_thrust_limit_n = 500.0",
            "reverse_thrust_limit_n = 300.0",
            "length_L_m = 0.5",
            "max_rudder_deg = 45.0",
            "max_speed_mps = 2.0",
            "heading_gain_K_u = 1.0",
        ]
    return "\n".join(lines) + "\n"


def load_scenario(n: int, directory: Path) -> tuple[Path, Any]:
    from asv_interface.config import load_config

    path = directory / f"fleet_{n}.toml"
    path.write_text(config_toml(n))
    return path, load_config(path)


def _fleet_state(cfg: Any) -> Any:
    """The FleetState at the start poses (for planning without the simulator)."""
    from gcs.vessel import FleetState, ObjectState, VesselState

    vs = tuple(
        VesselState(index=i, name=v.name, time_s=0.0, pose_world=np.array(v.start_pose_world,
                                                                           float),
                    velocity_world_mps=np.zeros(2), mode="HOLD", armed=False, latched=False,
                    link_healthy=True)
        for i, v in enumerate(cfg.vessels))
    obj = ObjectState(0.0, np.zeros(3), np.zeros(3), source="tracker")
    return FleetState(time_s=0.0, vessels=vs, object=obj)


# --- planning, each step in a child process with a time limit -----------------------------
def _plan_job(kind: str, config_path: str, conn: Any) -> None:
    from asv_interface.config import load_config
    from gcs.mission import Mission
    from gcs.mission_control import plan_attachment

    cfg = load_config(config_path)
    if kind == "global":
        from dataclasses import replace

        cfg = replace(cfg, attachment=replace(cfg.attachment, method="global"))
    state = _fleet_state(cfg)
    c0 = time.process_time()
    att = plan_attachment(cfg, state, state.object)
    out: dict[str, Any] = {"pose_cpu_s": time.process_time() - c0,
                           "iterations": att.iterations, "V": float(att.measure_final),
                           "poses_body": att.poses_body}
    if kind == "paper":
        m = Mission(cfg)
        m.attachment_body = att.poses_body
        c0 = time.process_time()
        m._start_engagement(state, state.object)
        out["dock_cpu_s"] = time.process_time() - c0
        out["engagement"] = m._engagement
    conn.send(out)
    conn.close()


def timed_plan(kind: str, config_path: Path, timeout_s: float) -> dict[str, Any] | None:
    """Run one planning job in a child process; None if it did not finish in time."""
    ctx = multiprocessing.get_context("fork" if sys.platform != "win32" else "spawn")
    rx, tx = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_plan_job, args=(kind, str(config_path), tx), daemon=True)
    p.start()
    tx.close()
    result = None
    if rx.poll(timeout_s):
        try:
            result = rx.recv()
        except EOFError:
            result = None
    p.join(1.0)
    if p.is_alive():
        p.kill()
        p.join()
    rx.close()
    return result


# --- the pymavlink floor ---------------------------------------------------------------------
def pymavlink_floor_us(messages: int = 4000) -> float:
    """CPU us per message of raw pymavlink: encode + sendto + recv + decode over loopback."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        a.connect(b.getsockname())
        tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        got = 0
        c0 = time.process_time()
        for k in range(messages):
            msg = tx.global_position_int_encode(k, 389786000, -764800000, 0, 0, 10, -5, 0,
                                                 9000)
            a.send(msg.pack(tx))
            data = b.recv(512)
            got += len(rx.parse_buffer(data) or ())
        cpu = time.process_time() - c0
    finally:
        a.close()
        b.close()
    return 1e6 * cpu / max(1, got)


# --- the control loop over MAVLink -----------------------------------------------------------
class _Counter:
    __slots__ = ("n",)

    def __init__(self) -> None:
        self.n = 0


def _stream_counter(link: Any) -> _Counter:
    c = _Counter()
    wanted = ("GLOBAL_POSITION_INT", "ATTITUDE")

    def on_msg(msg: Any) -> None:
        if msg.get_type() in wanted:
            c.n += 1
    link.add_listener(on_msg)
    return c


def _messages(transport: Any) -> tuple[int, int]:
    rx = tx = 0
    for ch in transport._channels():
        s = ch.link.stats()
        rx += s.messages_rx
        tx += s.messages_tx
    return rx, tx


def _window(transport: Any, tick: Any, seconds: float, counters: list[_Counter],
            paced_gc: bool) -> dict[str, Any]:
    """Tick at CONTROL_PERIOD_S wall for ``seconds``: the raw timing and traffic of the
    window. ``paced_gc``: the cyclic collector between ticks (the transport's
    :class:`gcs.gc_pacing.TickCollector`, as in production), else Python's automatic one."""
    collector = transport.gc
    if paced_gc:
        collector.start()
    else:
        collector.stop()
    pauses = _GcPauses()
    period = CONTROL_PERIOD_S
    rx0, tx0 = _messages(transport)
    s0 = sum(c.n for c in counters)
    cpu0 = time.process_time()
    start = time.perf_counter()
    due = start
    ticks: list[float] = []
    cpu_ms: list[float] = []  # per tick: the ticking thread's CPU time
    missed = 0
    gc.callbacks.append(pauses.on_gc)
    while True:
        now = time.perf_counter()
        if now - start >= seconds:
            break
        collector.between_ticks(due - now)  # as MavlinkFleetTransport.advance
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        pauses.in_tick = True
        state = transport.observe()
        transport.apply(tick(state))
        pauses.in_tick = False
        t1 = time.perf_counter()
        cpu_ms.append((time.thread_time() - c0) * 1e3)
        ticks.append(t1 - t0)
        due += period
        if t1 > due:
            missed += 1
            if t1 > due + period:  # drop the debt, as MavlinkFleetTransport.advance does
                due = t1
    gc.callbacks.remove(pauses.on_gc)
    rx1, tx1 = _messages(transport)
    return {"gc_in_tick_ms": pauses.in_tick_ms, "gc_between_ms": pauses.between_ms,
            "ticks": ticks, "cpu_ms": cpu_ms, "missed": missed,
            "wall": time.perf_counter() - start,
            "cpu": time.process_time() - cpu0, "rx": rx1 - rx0, "tx": tx1 - tx0,
            "streamed": sum(c.n for c in counters) - s0,
            }


def _summary(windows: list[dict[str, Any]]) -> dict[str, Any]:
    """One phase's row from its windows (pooled ticks, summed traffic)."""
    ticks = [t for w in windows for t in w["ticks"]]
    wall = sum(w["wall"] for w in windows)
    rx, tx = sum(w["rx"] for w in windows), sum(w["tx"] for w in windows)
    arr = np.array(ticks) * 1e3
    return {
        "ticks_ms": arr.tolist(),
        "ticks": len(ticks), "rate_hz": len(ticks) / wall, "p50_ms": float(np.median(arr)),
        "p99_ms": float(np.percentile(arr, 99)), "max_ms": float(arr.max()),
        "missed": sum(w["missed"] for w in windows), "rx_per_s": rx / wall,
        "tx_per_s": tx / wall,
        "cpu_us_per_msg": 1e6 * sum(w["cpu"] for w in windows) / max(1, rx + tx),
        "cpu_frac": sum(w["cpu"] for w in windows) / wall,
        "streamed_per_s": sum(w["streamed"] for w in windows) / wall,
        "gc_in_tick_ms": [d for w in windows for d in w["gc_in_tick_ms"]],
        "gc_between_ms": [d for w in windows for d in w["gc_between_ms"]],
        "cpu_ms": [x for w in windows for x in w["cpu_ms"]],
    }


class _GcPauses:
    """Every collection of the cyclic collector in a window (any thread): its wall
    duration, and whether it ran inside a tick (observe to apply) or between ticks."""

    def __init__(self) -> None:
        self.in_tick = False
        self.in_tick_ms: list[float] = []
        self.between_ms: list[float] = []
        self._started: dict[int, tuple[float, bool]] = {}

    def on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._started[info["generation"]] = (time.perf_counter(), self.in_tick)
            return
        t0, inside = self._started.pop(info["generation"], (time.perf_counter(), False))
        (self.in_tick_ms if inside else self.between_ms).append(
            1e3 * (time.perf_counter() - t0))


GC_ROUNDS = 3
"""``--gc both``: each phase as 2 x GC_ROUNDS windows, paced and automatic in ABBA order."""


def _loop(transport: Any, tick: Any, seconds: float, counters: list[_Counter],
          gc_mode: str = "paced") -> dict[str, dict[str, Any]]:
    """One phase: ``{"paced": row}``, ``{"automatic": row}`` or (``both``) the two
    collector modes interleaved in windows of the same run, each pooled into its row."""
    if gc_mode != "both":
        return {gc_mode: _summary([_window(transport, tick, seconds, counters,
                                           gc_mode == "paced")])}
    windows: dict[str, list[dict[str, Any]]] = {"paced": [], "automatic": []}
    part = seconds / (2 * GC_ROUNDS)
    for k in range(GC_ROUNDS):
        order = ("paced", "automatic") if k % 2 == 0 else ("automatic", "paced")
        for mode in order:
            windows[mode].append(_window(transport, tick, part, counters, mode == "paced"))
    transport.gc.start()
    return {mode: _summary(ws) for mode, ws in windows.items()}


def _plan(n: int, path: Path, plan_timeout_s: float, say: Any, global_pose: bool = True,
          ) -> tuple[dict[str, Any], dict | None]:
    """The report row's planning columns (paper and global pose generation, docking), and
    the paper plan (None: not finished within ``plan_timeout_s``). ``global_pose=False``:
    the global search is not timed (``pose_global_s`` "skipped")."""
    row: dict[str, Any] = {"n": n}
    say("planning (paper + docking)")
    paper = timed_plan("paper", path, plan_timeout_s)
    row["pose_paper_s"] = paper["pose_cpu_s"] if paper else None
    row["dock_s"] = paper.get("dock_cpu_s") if paper else None
    row["pose_paper_iterations"] = paper["iterations"] if paper else None
    if not global_pose:
        row["pose_global_s"] = "skipped"
    else:
        say("planning (global)")
        glob = timed_plan("global", path, plan_timeout_s)
        row["pose_global_s"] = glob["pose_cpu_s"] if glob else None
    row["plan_timeout_s"] = plan_timeout_s
    return row, paper


def _engaging_mission(cfg: Any, paper: dict | None, row: dict[str, Any]) -> Any:
    """A Mission put straight into its engage phase with the plan (the paper plan, else the
    initial phantoms with the Eq. 6 law); ``row["engage_law"]`` says which law."""
    from gcs.mission import Mission

    mission = Mission(cfg)
    from gcs.planner import off_tick_planner

    # over MAVLink the runner plans off the tick too (a worker process, started now)
    mission.planner = off_tick_planner(len(cfg.vessels), cfg.mission.control_period_s)
    if paper is not None:
        body = paper["poses_body"]
    else:  # the pose generator did not finish: the initial phantoms (NOTES P7) as the plan
        from gcs.mission_control import initial_phantom_poses

        st = _fleet_state(cfg)
        body = initial_phantom_poses(cfg, st, st.object)
    mission.attachment_body = body
    mission.latched_body = [p.copy() for p in body]
    if paper is not None and paper.get("engagement") is not None:
        from controllers.engagement import with_track_table

        # the table built off the tick, as the runner's planner hands plans over
        mission._engagement = with_track_table(paper["engagement"])
        row["engage_law"] = "docking"
    else:
        from dataclasses import replace

        from controllers.engagement import start_engagement
        from gcs.controller_settings import engagement_config

        ecfg = replace(engagement_config(cfg), method="paper")
        mission._engagement = start_engagement(
            ecfg, np.array([v.start_pose_world for v in cfg.vessels], float),
            mission._targets_world(_fleet_state(cfg).object),
            cfg.object.hull.vertices_m, 2.0, 1.0, 1.0)
        row["engage_law"] = "eq6"
    mission.phase = "engage"
    return mission


def _engage_tick(mission: Any) -> Any:
    def tick(state: Any) -> list:
        obj = state.object
        mission._observe_geometry(state, obj)
        if obj is None:
            return []
        return mission._phase_engage(state, obj)

    return tick


def _manipulate_tick(mission: Any, n: int) -> Any:
    from gcs.vessel import ThrustCommand

    def tick(state: Any) -> list:
        obj = state.object
        mission._observe_geometry(state, obj)
        if obj is None:
            return []
        thrust, _ = mission._allocate(obj, state.time_s)
        return [(i, ThrustCommand(f)) for i, f in enumerate(thrust.tolist())]

    return tick


def run_size(n: int, seconds: float, plan_timeout_s: float, directory: Path,
             log: Any = None, sim_workers: int = 1, gc_mode: str = "paced",
             sim_cpu_policy: str | None = None,
             global_pose: bool = True) -> dict[str, Any]:
    from gcs.sim_process import SimulatorProcess
    from gcs.transport_mavlink import MavlinkFleetTransport

    def say(text: str) -> None:
        if log is not None:
            print(f"  [n={n}] {text}", file=log, flush=True)

    path, cfg = load_scenario(n, directory)
    row, paper = _plan(n, path, plan_timeout_s, say, global_pose)
    mission = _engaging_mission(cfg, paper, row)

    say("simulator")
    row["floor_us"] = pymavlink_floor_us()
    with SimulatorProcess(path, speedup=1.0, startup_delay_s=0.0,
                          ready_timeout_s=60.0 + n, workers=sim_workers,
                          cpu_policy=sim_cpu_policy) as sim:
        transport = MavlinkFleetTransport(cfg, speedup=1.0, connections=sim.connections(),
                                          tracker_connection=sim.tracker_connection())
        try:
            counters = [_stream_counter(ch.link) for ch in transport.vessels]
            t0 = time.perf_counter()
            missing = transport.wait_for_links(30.0 + n / 4, require_pose=True)
            row["connect_s"] = time.perf_counter() - t0
            row["missing_links"] = len(missing)
            time.sleep(1.0)  # the telemetry rates have been requested; let them start
            mission.start_time_s = mission.phase_started_s = mission.engage_started_s = None
            say(f"engagement {seconds:g} s")
            row["engage"] = _loop(transport, _engage_tick(mission), seconds, counters,
                                  gc_mode)
            row["engage_failure"] = mission.failure
            say(f"manipulation {seconds:g} s")
            row["manipulate"] = _loop(transport, _manipulate_tick(mission, n), seconds,
                                      counters, gc_mode)
            row["streams_requested_per_s"] = 2 * cfg.gcs.telemetry_hz * n
        finally:
            try:
                transport.close()
            except RuntimeError as exc:  # a failure on the way out must not lose the row
                say(f"transport close failed: {type(exc).__name__}: {exc}")
                row["close_error"] = f"{type(exc).__name__}: {exc}"
            mission.planner.close()
    row["sim_stats"] = _sim_stats(sim)
    # the floor once more with the simulator gone, the lower one kept (a measurement taken
    # while something else disturbs this process can only be too high)
    row["floor_us"] = min(row["floor_us"], pymavlink_floor_us())
    return row


def _sim_stats(sim: Any, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The simulator's own delivered / requested count (its ``STATS`` line on stderr at
    exit, :mod:`vehicle_sim.telemetry_account`), once the stopped process's stderr is read."""
    import json

    deadline = time.monotonic() + timeout_s
    while True:
        lines = [ln for ln in list(sim._stderr_tail) if ln.startswith("STATS ")]
        if lines:
            return dict(json.loads(lines[-1][len("STATS "):]))
        if time.monotonic() > deadline:
            return None
        time.sleep(0.02)


# --- report ----------------------------------------------------------------------------------
def _fmt_s(v: float | str | None, timeout: float) -> str:
    if isinstance(v, str):
        return v
    return f"> {timeout:g} (not finished)" if v is None else f"{v:.2f}"


def _pauses(ms: list[float]) -> str:
    return f"{len(ms)}, {max(ms):.1f}" if ms else "0"


def _phase_runs(rows: list[dict[str, Any]]
                ) -> Iterator[tuple[dict[str, Any], str, str, dict[str, Any]]]:
    """(row, phase, gc mode, its summary) for every phase window that ran, in table order."""
    for r in rows:
        for ph in ("engage", "manipulate"):
            for gc_mode in ("paced", "automatic"):
                m = r.get(ph, {}).get(gc_mode)
                if m:
                    yield r, ph, gc_mode, m


def markdown(rows: list[dict[str, Any]], seconds: float) -> str:
    head = ("| N | phase | rate (Hz) | p50 tick (ms) | p99 tick (ms) | max (ms) | missed "
            "| msgs in/s | msgs out/s | telemetry delivered | GCS CPU us/msg | floor us/msg "
            "| ratio | GCS CPU (cores) |")
    lines = [head, "|" + "---:|" * 14]
    for r, ph, gc_mode, m in _phase_runs(rows):
        label = ph if ph == "manipulate" else f"engage ({r['engage_law']})"
        if len(r[ph]) > 1:
            label += f", gc {gc_mode}"
        delivered = m["streamed_per_s"] / r["streams_requested_per_s"]
        lines.append(
            f"| {r['n']} | {label} | {m['rate_hz']:.1f} | {m['p50_ms']:.1f} "
            f"| {m['p99_ms']:.1f} | {m['max_ms']:.0f} | {m['missed']}/{m['ticks']} "
            f"| {m['rx_per_s']:.0f} | {m['tx_per_s']:.0f} | {100 * delivered:.0f} % "
            f"| {m['cpu_us_per_msg']:.0f} | {r['floor_us']:.0f} "
            f"| {m['cpu_us_per_msg'] / r['floor_us']:.1f}x | {m['cpu_frac']:.2f} |")
    lines += ["", "| N | phase | cyclic GC collections inside ticks: count, max (ms) "
              "| between ticks: count, max (ms) |", "|---:|---:|---:|---:|"]
    for r, ph, gc_mode, m in _phase_runs(rows):
        lines.append(f"| {r['n']} | {ph}, gc {gc_mode} | {_pauses(m['gc_in_tick_ms'])} "
                     f"| {_pauses(m['gc_between_ms'])} |")
    lines += ["", "| N | phase | tick's CPU time p50 / p99 (ms) | tick's time off CPU (wall - CPU) "
              "p50 / p99 / max (ms) |", "|---:|---:|---:|---:|"]
    for r, ph, gc_mode, m in _phase_runs(rows):
        if m["cpu_ms"]:
            cpu_ms = np.array(m["cpu_ms"])
            # (the CPU clock is read just outside the wall clock: a hair more)
            off_ms = np.maximum(np.array(m["ticks_ms"]) - cpu_ms, 0.0)
            lines.append(f"| {r['n']} | {ph}, gc {gc_mode} "
                         f"| {np.median(cpu_ms):.1f} / {np.percentile(cpu_ms, 99):.1f} "
                         f"| {np.median(off_ms):.2f} / {np.percentile(off_ms, 99):.2f} "
                         f"/ {off_ms.max():.1f} |")
    lines += ["", "| N | simulator's own count: delivered/requested (sim time) | (wall) "
              "| sim s per wall s | sim CPU s per sim s |", "|---:|---:|---:|---:|---:|"]
    for r in rows:
        st = r.get("sim_stats")
        if st:
            cpu = st.get("cpu_s")  # the whole run's, start-up included
            each = [cpu, *st.get("workers_cpu_s", [])]  # --sim-workers: owner + workers
            sim_s = max(1e-9, st["sim_s"])
            per_sim = "-" if cpu is None else f"{sum(each) / sim_s:.2f}" + (
                f" ({' + '.join(f'{c / sim_s:.2f}' for c in each)})" if len(each) > 1 else "")
            lines.append(f"| {r['n']} | {100 * st['delivered_of_requested_sim']:.1f} % "
                         f"| {100 * st['delivered_of_requested_wall']:.1f} % "
                         f"| {st['sim_s'] / max(1e-9, st['wall_s']):.2f} "
                         f"| {per_sim} |")
    lines += ["", "| N | pose paper (CPU s) | paper iterations | pose global (CPU s) "
              "| docking plan (CPU s) |", "|---:|---:|---:|---:|---:|"]
    for r in rows:
        t = r["plan_timeout_s"]
        lines.append(f"| {r['n']} | {_fmt_s(r['pose_paper_s'], t)} "
                     f"| {r['pose_paper_iterations'] or '-'} "
                     f"| {_fmt_s(r['pose_global_s'], t)} | {_fmt_s(r['dock_s'], t)} |")
    lines.append("")
    lines.append(f"{seconds:g} s of each phase at {1 / CONTROL_PERIOD_S:g} Hz; telemetry "
                 "delivered = GLOBAL_POSITION_INT + ATTITUDE received / requested.")
    return "\n".join(lines)


def run(sizes: list[int], seconds: float, plan_timeout_s: float,
        log: Any = None, sim_workers: int = 1, gc_mode: str = "paced",
        global_pose: bool = True, sim_cpu_policy: str | None = None) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="fleet_scale_") as tmp:
        for n in sizes:
            rows.append(run_size(n, seconds, plan_timeout_s, Path(tmp), log,
                                 sim_workers=min(sim_workers, n), gc_mode=gc_mode,
                                 global_pose=global_pose, sim_cpu_policy=sim_cpu_policy))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, DEFAULT_SIZES)))
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="wall seconds of each phase (engagement, manipulation)")
    ap.add_argument("--plan-timeout", type=float, default=120.0,
                    help="wall seconds allowed to each planning step")
    ap.add_argument("--quick", action="store_true", help="N = 4, 2 s per phase")
    ap.add_argument("--sim-workers", type=int, default=1, metavar="K",
                    help="the simulator's --workers (endpoint processes; default 1)")
    ap.add_argument("--gc", choices=("paced", "automatic", "both"), default="paced",
                    help="the cyclic garbage collector: paced between ticks as the ground "
                         "station runs it (default), Python's automatic trigger, or both "
                         "interleaved in windows of each phase (ABBA, 3 rounds)")
    ap.add_argument("--sim-cpu-policy", choices=CPU_POLICIES, default=None,
                    help="the simulator's --cpu-policy (default: none given, the policy "
                         "this process runs under)")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s.strip()]
    seconds, timeout = a.seconds, a.plan_timeout
    if a.quick:
        sizes, seconds, timeout = [4], 2.0, 60.0
    if any(not 1 <= n <= 253 for n in sizes):
        print("error: --sizes: each N must be 1..253 (MAVLink sysids)", file=sys.stderr)
        return 2
    if a.sim_workers < 1:
        print("error: --sim-workers: must be an integer >= 1", file=sys.stderr)
        return 2
    rows = run(sizes, seconds, timeout, log=sys.stderr, sim_workers=a.sim_workers,
               gc_mode=a.gc, sim_cpu_policy=a.sim_cpu_policy)
    print(markdown(rows, seconds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
