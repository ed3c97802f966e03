"""``python -m gcs``: simulate | demo | run | goal | replay | summary | plot | watch.

- ``simulate --config FILE [--out DIR]``: the mission in-process against the simulated world
  (deterministic, fast); writes summary.json, mission.mcap and the Fig. 4-9 analogues.
- ``demo``: starts the bundled MAVLink simulator as a child process and runs the same
  mission over UDP with a live status table.
- ``run --config FILE``: the mission against whatever the config's connections point at
  (refused, exit 2, over a fleet found armed and latched); ``--resume [RUN_DIR]``
  continues a run that stopped mid-move (:mod:`gcs.resume`).
- ``replay FILE``: what a recorded mission did, re-published on Zenoh at the recorded pace.
- ``summary FILE``: the summary JSON of a recording (also of a truncated one).
- ``plot FILE --out DIR``: the Fig. 4-9 analogues from a recording alone.
- ``watch [--connect ENDPOINT]``: the live status table from Zenoh (from another machine).
- ``keys create|id|install``: MAVLink 2 signing keys (see :mod:`gcs.keys`).

Every run writes into its own ``runs/<UTC time>-<mission name>/`` unless ``--out DIR`` is
given (refused if DIR is not empty, unless ``--force``). ``--foxglove`` serves the live
Foxglove view (see :mod:`gcs.foxglove_live`).

Exit codes: 0 success, 1 mission failed, 2 bad input (config, arguments), 130 Ctrl-C,
143 SIGTERM (vessels are left at zero thrust in HOLD in every case).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from asv_interface.cli_common import LOG_LEVELS, configure_logging, package_version
from asv_interface.config import ConfigError, MissionConfig, load_config

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_SIGINT, EXIT_SIGTERM = 0, 1, 2, 130, 143
# configs/ ships inside the package (gcs/_configs links to it; pyproject package-data), so a
# non-editable install runs `swarm-gcs demo` / `simulate` from any directory
DEFAULT_CONFIG = (Path(__file__).resolve().parent / "_configs" / "paper.toml").resolve()
_LATEST = "<latest>"  # --resume without a directory


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line naming the flag (``error: argument --x: ...``), exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    prog = "swarm-gcs" if Path(sys.argv[0]).name == "swarm-gcs" else "python -m gcs"
    p = OneLineParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--log-level", choices=LOG_LEVELS, default="warning",
                   help="diagnostics on stderr from this level up (default: warning)")
    sub = p.add_subparsers(dest="command")

    s = sub.add_parser("simulate", help="run the mission in-process (deterministic)")
    s.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    _add_output_arguments(s)
    s.add_argument("--allocator", choices=("pinv", "paper", "optimal"),
                   help="override manipulation.allocator")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="the mission over MAVLink against the bundled simulator")
    d.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    _add_output_arguments(d)
    d.add_argument("--speedup", type=float, default=2.0,
                   help="simulation speed relative to real time (default 2)")
    d.add_argument("--startup-delay", type=float, default=None,
                   help="simulated autopilot start-up time (default: the config's)")
    d.add_argument("--no-figures", action="store_true")
    d.add_argument("--no-zenoh", action="store_true", help="do not publish telemetry on Zenoh")
    d.set_defaults(func=cmd_demo)

    r = sub.add_parser("run", help="the mission against the config's MAVLink connections")
    r.add_argument("--config", type=Path, required=True)
    _add_output_arguments(r)
    r.add_argument("--speedup", type=float, default=1.0,
                   help="only for a simulator started with --speedup K")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--no-zenoh", action="store_true")
    r.add_argument("--resume", nargs="?", const=_LATEST, default=None, metavar="RUN_DIR",
                   help="continue a run that stopped mid-move (e.g. the ground station was "
                        "killed): re-attach to the latched fleet and finish the remaining "
                        "waypoints (default: the most recent run of this mission under runs/)")
    r.set_defaults(func=cmd_run)

    g = sub.add_parser("goal", help="send a new goal to a running mission (over Zenoh)")
    g.add_argument("--connect", default="tcp/127.0.0.1:7447",
                   help="the mission's Zenoh endpoint (default tcp/127.0.0.1:7447)")
    g.add_argument("--prefix", default="swarm")
    g.add_argument("--position", nargs=2, type=float, metavar=("X_M", "Y_M"), action="append",
                   required=True, help="object position (repeat for waypoints)")
    g.add_argument("--heading-deg", type=float, action="append", required=True,
                   help="object heading for each --position")
    g.add_argument("--config", type=Path, default=None,
                   help="check the goal against this mission's operating area first")
    g.set_defaults(func=cmd_goal)

    from gcs.keys import add_keys_arguments

    add_keys_arguments(sub)

    try:
        from gcs.replay import add_replay_arguments, run_replay

        rp = sub.add_parser("replay", help="summarise / republish a recorded mission")
        add_replay_arguments(rp)
        rp.set_defaults(func=run_replay)
    except ImportError:  # pragma: no cover
        pass
    _add_log_commands(sub)
    return p


# --- issue 9: output directories, log tools, live views ----------------------------------------
RUNS_DIR = Path("runs")


class OutDirError(ConfigError):
    """--out cannot be used (exit 2, one line)."""


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--accept-unsafe-params", action="store_true",
                   help="go on (with warnings) when the pre-flight check finds boat "
                        "parameters that leave a boat pushing if the ground station dies")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: runs/<UTC time>-<mission name>/); "
                        "must be empty unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it is not empty (files there are replaced)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the live Foxglove view (WebSocket; [foxglove] in the config)")
    p.add_argument("--foxglove-port", type=int, default=None,
                   help="port of the Foxglove server (default: [foxglove] port, 8765)")


def _add_log_commands(sub: Any) -> None:
    from gcs.replay import add_plot_arguments, add_summary_arguments, run_plot, run_summary
    from gcs.watch import add_watch_arguments, run_watch

    sm = sub.add_parser("summary", help="print a recording's summary JSON (also truncated)")
    add_summary_arguments(sm)
    sm.set_defaults(func=run_summary)
    pl = sub.add_parser("plot", help="draw the Fig. 4-9 analogues from a recording")
    add_plot_arguments(pl)
    pl.set_defaults(func=run_plot)
    w = sub.add_parser("watch", help="live status table from the ground station's Zenoh bus")
    add_watch_arguments(w)
    w.set_defaults(func=run_watch)


def default_run_dir(mission_name: str, now: float | None = None,
                    root: Path = RUNS_DIR) -> Path:
    """``runs/<UTC timestamp>-<mission name>/``, never an existing directory.

    >>> default_run_dir("paper/iv", now=0.0, root=Path("/nonexistent")).name
    '19700101T000000Z-paper_iv'
    """
    from gcs.records import safe_name

    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now is None else now))
    base = root / f"{stamp}-{safe_name(mission_name)}"
    path, k = base, 2
    while path.exists():
        path = base.with_name(f"{base.name}-{k}")
        k += 1
    return path


def prepare_out(out: Path | None, cfg: MissionConfig, force: bool = False) -> Path:
    """The run's output directory, created; :class:`OutDirError` if ``out`` is not empty
    (a second run must not silently replace the first one's log) unless ``force``."""
    if out is None:
        out = default_run_dir(cfg.name)
    elif out.exists() and not out.is_dir():
        raise OutDirError(f"--out {out}: exists and is not a directory")
    elif out.is_dir() and any(out.iterdir()):
        if not force:
            raise OutDirError(f"--out {out}: not empty (a run is already there); "
                              "use another directory, or --force to replace its files")
        from gcs.plots import FIGURES

        for name in ("mission.mcap", "summary.json", *FIGURES):  # no mix of two runs
            (out / name).unlink(missing_ok=True)
    return _prepare_out(out)


def _start_foxglove(args: argparse.Namespace, cfg: MissionConfig) -> Any | None:
    """The live Foxglove server if --foxglove or [foxglove] enabled; None otherwise."""
    if not (getattr(args, "foxglove", False) or cfg.foxglove.enabled):
        return None
    from gcs.foxglove_live import FoxgloveLive, FoxgloveLiveError

    port = args.foxglove_port if getattr(args, "foxglove_port", None) is not None \
        else cfg.foxglove.port
    try:
        live = FoxgloveLive(host=cfg.foxglove.host, port=port)
    except FoxgloveLiveError as exc:
        print(f"warning: live Foxglove view disabled ({exc})", file=sys.stderr)
        return None
    print(f"FOXGLOVE {live.url}  (Foxglove app: Open connection -> Foxglove WebSocket)",
          file=sys.stderr, flush=True)
    return live


def _record_mavlink(transport: Any, recorder: Any) -> None:
    """Record the MAVLink traffic of each vessel (and the tracker): every message received
    (a link listener) and every message sent (the link's ``send``, wrapped here so that
    gcs/link.py needs no hook)."""
    from gcs.transport_mavlink import TRACKER_NAME

    for name in [v.name for v in transport.cfg.vessels] + [TRACKER_NAME]:
        try:
            link = transport.link(name)
        except KeyError:
            continue
        link.add_listener(recorder.mavlink_listener(name, "rx"))
        on_tx = recorder.mavlink_listener(name, "tx")
        send = link.send

        def send_and_record(msg: Any, _send: Any = send, _on_tx: Any = on_tx) -> bool:
            ok = _send(msg)
            if ok:
                _on_tx(msg)
            return ok

        link.send = send_and_record


def _figures_from_log(out: Path, mission: Any) -> list[Path]:
    """The figures, drawn from the run's own recording (the same path as ``gcs plot``)."""
    from gcs.plots import figure_data_from_recording, write_figures
    from gcs.replay import RecordingError, read_mission

    try:
        data = figure_data_from_recording(read_mission(out / "mission.mcap"))
    except RecordingError as exc:
        print(f"warning: figures from memory, the recording is unreadable ({exc})",
              file=sys.stderr)
        data = None
    return write_figures(data if data is not None else mission, out)


def _end_of_run(transport: Any, mission: Any, board: Any, bus: Any | None, summary: dict,
                view: Any | None = None) -> dict[str, str]:
    """After the safe stop: the final modes in the table and on the bus, the summary."""
    from gcs.status_view import final_modes, render_status

    modes = final_modes(transport, [v.name for v in mission.cfg.vessels])
    snap = board.finish(modes)
    if snap is not None and view is not None:
        view.update(render_status(snap), force=True)
    if bus is not None:
        for what, fn in (("status", lambda: bus.publish_status(snap)),
                         ("summary", lambda: bus.publish_summary(summary))):
            try:
                if what == "summary" or snap is not None:
                    fn()
            except Exception as exc:  # noqa: BLE001 - telemetry is a side output
                print(f"warning: publishing the final {what} failed ({exc})", file=sys.stderr)
    return modes


# --- simulate -------------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    from gcs.mission import Mission
    from gcs.runner import run_mission
    from gcs.status_view import StatusBoard
    from gcs.transport_inproc import InProcessTransport

    cfg = _load(args.config, allocator=args.allocator)
    out = prepare_out(args.out, cfg, args.force)
    mission = Mission(cfg)
    transport = InProcessTransport(cfg)
    if not _preflight(args, cfg, transport):
        return EXIT_USAGE
    progress = _Progress(quiet=args.quiet)
    live = _start_foxglove(args, cfg)
    t0 = time.monotonic()
    try:
        with _OperatorSignals() as signals, \
                _open_recorder(out, cfg, "in-process", mission, live) as recorder:
            summary = run_mission(mission, transport, recorder=recorder, on_tick=progress.tick,
                                  stop_event=signals.stop)
    finally:
        if live is not None:
            live.close()
    modes = _end_of_run(transport, mission, StatusBoard(cfg.name), None, summary)
    if not args.quiet:
        print("final modes: " + ", ".join(f"{k} {v}" for k, v in modes.items()),
              file=sys.stderr)
    code = _finish(args, cfg, mission, summary, out, time.monotonic() - t0)
    return signals.exit_code(code)


# --- demo / run --------------------------------------------------------------------------------
def cmd_demo(args: argparse.Namespace) -> int:
    from gcs.sim_process import SimulatorProcess

    cfg = _load(args.config)
    problem = flag_problem(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    out = prepare_out(args.out, cfg, args.force)
    print(f"starting the bundled simulator ({cfg.source_path}, speedup {args.speedup:g}) ...",
          file=sys.stderr)
    with SimulatorProcess(args.config, speedup=args.speedup,
                          startup_delay_s=args.startup_delay) as sim:
        print(f"simulator ready: {sim.ports}", file=sys.stderr)
        return _run_mavlink(args, cfg, out, connections=sim.connections(),
                            tracker_connection=sim.tracker_connection())


def flag_problem(args: argparse.Namespace) -> str:
    """The first bad numeric flag of ``demo`` / ``run``, one line naming it ("" if none)."""
    speedup = getattr(args, "speedup", 1.0)
    if not (math.isfinite(speedup) and speedup > 0):
        return f"--speedup: must be a finite number > 0 (got {speedup:g})"
    if speedup > 1000:
        return f"--speedup: must be <= 1000 (got {speedup:g})"
    delay = getattr(args, "startup_delay", None)
    if delay is not None and not (math.isfinite(delay) and delay >= 0):
        return f"--startup-delay: must be a finite number >= 0 (got {delay:g})"
    return ""


def cmd_run(args: argparse.Namespace) -> int:
    cfg = _load(args.config)
    problem = flag_problem(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    mission = None
    if getattr(args, "resume", None) is not None:
        from gcs.resume import ResumedMission, find_last_run, read_resume_point

        run_dir = (find_last_run(cfg, RUNS_DIR) if args.resume == _LATEST
                   else Path(args.resume))
        point = read_resume_point(run_dir, cfg)
        if args.out is not None and args.out.resolve() == point.run_dir.resolve():
            raise OutDirError(f"--out {args.out}: that is the run being resumed; a resumed "
                              "run writes a new directory")
        mission = ResumedMission(cfg, point)
        print(f"resuming {point.run_dir} (stopped in phase {point.phase} at t = "
              f"{point.time_s:.1f} s, {len(point.waypoints)} waypoint(s) to go)",
              file=sys.stderr)
    out = prepare_out(args.out, cfg, args.force)
    return _run_mavlink(args, cfg, out, connections=None, tracker_connection=None,
                        mission=mission, refuse_latched=mission is None)


def _run_mavlink(args: argparse.Namespace, cfg: MissionConfig, out: Path,
                 connections: dict[str, str] | None, tracker_connection: str | None,
                 mission: Any = None, refuse_latched: bool = False) -> int:
    from gcs.mission import Mission
    from gcs.run_outputs import RunBus
    from gcs.runner import run_mission
    from gcs.status_view import LiveView, StatusBoard, render_status
    from gcs.transport_mavlink import MavlinkFleetTransport

    mission = mission if mission is not None else Mission(cfg)
    transport = MavlinkFleetTransport(cfg, speedup=args.speedup, connections=connections,
                                      tracker_connection=tracker_connection)
    bus = live = None
    board = StatusBoard(cfg.name)
    if refuse_latched:
        from gcs.resume import latched_vessels, wait_for_fleet

        try:
            held = latched_vessels(*wait_for_fleet(transport, cfg))
        except BaseException:
            transport.close()
            raise
        if held:
            transport.close()
            _remove_if_empty(out)
            print(f"error: the fleet is armed and latched ({', '.join(held)}: gripper "
                  "closed): a plain run would plan anew over it; continue the last run with "
                  "gcs run --resume [RUN_DIR] (or release the grippers first)",
                  file=sys.stderr)
            return EXIT_USAGE
    try:
        if not _preflight(args, cfg, transport):
            return EXIT_USAGE
        view = LiveView()
        stats_fn = getattr(transport, "link_stats", None)

        def on_tick(m: Mission, state: Any, commands: Any) -> None:
            if m.finished or view.due():  # the table costs time: build it only to draw it
                view.update(render_status(board.update(m, state, commands,
                                                       stats_fn() if stats_fn else None)),
                            force=m.finished)

        bus = _open_bus(cfg, disabled=args.no_zenoh)
        goals = _remote_goals(cfg, bus)
        live = _start_foxglove(args, cfg)
        t0 = time.monotonic()
        with _OperatorSignals() as signals, \
                _open_recorder(out, cfg, "mavlink", mission, live) as recorder:
            _record_mavlink(transport, recorder)
            summary = run_mission(
                mission, transport, recorder=recorder,
                bus=None if bus is None else RunBus(bus, mission, StatusBoard(cfg.name),
                                                    stats_fn),
                on_tick=on_tick, stop_event=signals.stop, goals=goals)
        transport.close()  # done already by the runner; idempotent
        _end_of_run(transport, mission, board, bus, summary, view)
    finally:
        transport.close()  # idempotent: also covers a failure before the mission started
        if bus is not None:
            bus.close()
        if live is not None:
            live.close()
    code = _finish(args, cfg, mission, summary, out, time.monotonic() - t0)
    return signals.exit_code(code)


def _preflight(args: argparse.Namespace, cfg: MissionConfig, transport: Any) -> bool:
    """The pre-flight parameter check (gcs/preflight.py): False = refused (exit 2)."""
    from gcs.preflight import run_preflight

    return run_preflight(transport, cfg, accept_unsafe=bool(args.accept_unsafe_params),
                         out=sys.stderr)


class _OperatorSignals:
    """Ctrl-C / SIGTERM set an event the runner polls: the mission stops safely (zero
    thrust, HOLD), the recording and summary are written, and the exit code says why."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.received: list[int] = []
        self._old: dict[int, Any] = {}

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.received.append(signum)
        self.stop.set()

    def __enter__(self) -> _OperatorSignals:
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._on_signal)
                         for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *_exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def exit_code(self, code: int) -> int:
        if not self.received:
            return code
        return EXIT_SIGTERM if self.received[0] == signal.SIGTERM else EXIT_SIGINT


def _remote_goals(cfg: MissionConfig, bus: Any) -> Any:
    """A GoalInbox fed from Zenoh if the config allows remote goals, else None."""
    if bus is None:
        return None
    if not cfg.bus.remote_goals:
        print(f"telemetry on Zenoh {bus.locators} under '{cfg.bus.prefix}/' (remote goals "
              "off: bus.remote_goals = false)", file=sys.stderr)
        return None
    from gcs.goals import GoalInbox, subscribe_goals

    goals = GoalInbox(cfg.mission)
    subscribe_goals(bus, goals)
    print(f"telemetry on Zenoh {bus.locators} under '{cfg.bus.prefix}/'; new goals "
          f"on '{cfg.bus.prefix}/mission/goal'; watch it with: python -m gcs watch "
          "--connect ENDPOINT (keys: docs/telemetry.md)", file=sys.stderr)
    return goals


def cmd_goal(args: argparse.Namespace) -> int:
    from asv_interface.endpoints import check_zenoh_endpoint
    from gcs.bus import BusError, open_session
    from gcs.goals import parse_goal

    if len(args.position) != len(args.heading_deg):
        print("error: --heading-deg: give one per --position", file=sys.stderr)
        return EXIT_USAGE
    try:
        check_zenoh_endpoint(args.connect)
    except ValueError as exc:
        print(f"error: --connect: {exc}", file=sys.stderr)
        return EXIT_USAGE
    payload = {"waypoints": [{"position_m": list(p), "heading_deg": h}
                             for p, h in zip(args.position, args.heading_deg, strict=True)]}
    limits = load_config(args.config).mission if args.config is not None else None
    try:
        parse_goal(payload, limits)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        import zenoh

        session = open_session(listen=[], connect=[args.connect], require_connect=True)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    try:
        session.put(f"{args.prefix}/mission/goal", zenoh.ZBytes(json.dumps(payload).encode()))
        time.sleep(0.2)  # let the sample leave before the session closes
    finally:
        session.close()
    print(f"goal sent to {args.connect}: {payload}", file=sys.stderr)
    return EXIT_OK


# --- shared pieces --------------------------------------------------------------------------
def _load(path: Path, allocator: str | None = None) -> MissionConfig:
    cfg = load_config(path)
    if allocator is not None:
        from dataclasses import replace

        cfg = replace(cfg, manipulation=replace(cfg.manipulation, allocator=allocator))
    return cfg


def _remove_if_empty(out: Path) -> None:
    """A run refused before it started leaves no empty run directory behind."""
    with contextlib.suppress(OSError):
        out.rmdir()


def _prepare_out(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create ({exc.strerror or exc})") from None
    return out


def _open_recorder(out: Path, cfg: MissionConfig, transport: str, mission: Any = None,
                   live: Any = None):
    from gcs.recorder import McapRecorder
    from gcs.run_outputs import RunRecorder

    meta = {"config_path": cfg.source_path, "config": cfg.raw, "transport": transport}
    rec = McapRecorder(out / "mission.mcap", metadata=meta)
    if mission is None:
        return rec
    try:
        return RunRecorder(rec, mission, live=live)
    except BaseException:
        rec.close()
        raise


def _open_bus(cfg: MissionConfig, disabled: bool) -> Any | None:
    if disabled or not cfg.bus.enabled:
        return None
    try:
        from gcs.bus import TelemetryBus

        return TelemetryBus(cfg.bus.prefix, listen=list(cfg.bus.listen) or None,
                            connect=list(cfg.bus.connect) or None, security=cfg.bus)
    except Exception as exc:  # noqa: BLE001 - telemetry is optional; say why and go on
        print(f"warning: Zenoh telemetry disabled ({exc})", file=sys.stderr)
        return None


def _finish(args: argparse.Namespace, cfg: MissionConfig, mission: Any, summary: dict,
            out: Path, wall_s: float) -> int:
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figures = []
    if not getattr(args, "no_figures", False):
        figures = _figures_from_log(out, mission)
    m = summary["manipulation"]
    e = summary["engagement"]
    print(f"\nmission {cfg.name}: {'SUCCESS' if summary['success'] else 'FAILED'}"
          f"{'' if summary['success'] else ' (' + str(summary.get('failure')) + ')'}",
          file=sys.stderr)
    print(f"  latched: {sum(e['latched'])}/{len(e['latched'])}, hull intrusion "
          f"{e['max_hull_intrusion_m']:.3f} m; settle time {m['settle_time_s']} s, final error "
          f"{[round(x, 4) for x in (m['final_error'] or [])]}, max thrust ratio "
          f"{m['max_thrust_ratio']:.3f}  ({wall_s:.1f} s wall)", file=sys.stderr)
    if summary.get("resumed_from"):
        print(f"  resumed from {summary['resumed_from']}", file=sys.stderr)
    print(f"  files: {out / 'summary.json'}, {out / 'mission.mcap'}"
          + (f", {len(figures)} figures in {out}/" if figures else ""), file=sys.stderr)
    print(json.dumps(summary))
    return EXIT_OK if summary["success"] else EXIT_FAILED


class _Progress:
    """Progress lines for long runs: every phase change and every 10 s of mission time."""

    def __init__(self, quiet: bool = False, every_s: float = 10.0) -> None:
        self.quiet = quiet
        self.every_s = every_s
        self._phase = ""
        self._next = 0.0

    def tick(self, mission: Any, state: Any, commands: Any) -> None:
        if self.quiet:
            return
        t = state.time_s
        if mission.phase != self._phase or t >= self._next:
            obj = state.object
            err = ""
            if obj is not None:
                e = mission.target_pose - obj.pose_world
                err = f", object {((e[0] ** 2 + e[1] ** 2) ** 0.5):.2f} m from target"
            latched = sum(v.latched for v in state.vessels)
            print(f"[t={t:6.1f} s] {mission.phase:<10} latched {latched}/{len(state.vessels)}"
                  f"{err}", file=sys.stderr, flush=True)
            self._phase = mission.phase
            self._next = t + self.every_s
