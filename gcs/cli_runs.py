"""The pieces every mission command of ``python -m gcs`` shares (:mod:`gcs.cli`): the run's
output directory, the recorder, the Zenoh bus, the live Foxglove view, the operator's
signals, the pre-flight check and the end-of-run report.

Exit codes: 0 success, 1 mission failed, 2 bad input (config, arguments), 130 Ctrl-C,
143 SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from asv_interface.config import ConfigError, MissionConfig, load_config

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_SIGINT, EXIT_SIGTERM = 0, 1, 2, 130, 143
RUNS_DIR = Path("runs")


class OutDirError(ConfigError):
    """--out cannot be used (exit 2, one line)."""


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


def start_foxglove(args: argparse.Namespace, cfg: MissionConfig) -> Any | None:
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


def record_mavlink(transport: Any, recorder: Any) -> None:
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


def end_of_run(transport: Any, mission: Any, board: Any, bus: Any | None, summary: dict,
                view: Any | None = None) -> dict[str, str]:
    """After the safe stop: the final modes in the table and on the bus, the summary."""
    from gcs.status_view import final_modes, render_status

    modes = final_modes(transport, [v.name for v in mission.cfg.vessels])
    snap = board.finish(modes)
    if snap is not None and view is not None:
        view.update(render_status(snap), force=True)
    if bus is not None:
        for what, fn in (("status", lambda: bus.publish_status(snap, final=True)),
                         ("summary", lambda: bus.publish_summary(summary))):
            try:
                if what == "summary" or snap is not None:
                    fn()
            except Exception as exc:  # noqa: BLE001 - telemetry is a side output
                print(f"warning: publishing the final {what} failed ({exc})", file=sys.stderr)
    return modes


def preflight_check(args: argparse.Namespace, cfg: MissionConfig, transport: Any) -> bool:
    """The pre-flight parameter check (gcs/preflight.py): False = refused (exit 2)."""
    from gcs.preflight import run_preflight

    return run_preflight(transport, cfg, accept_unsafe=bool(args.accept_unsafe_params),
                         out=sys.stderr)


class OperatorSignals:
    """Ctrl-C / SIGTERM set an event the runner polls: the mission stops safely (zero
    thrust, HOLD), the recording and summary are written, and the exit code says why."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.received: list[int] = []
        self._old: dict[int, Any] = {}

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.received.append(signum)
        self.stop.set()

    def __enter__(self) -> OperatorSignals:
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


def load_mission_config(path: Path, allocator: str | None = None) -> MissionConfig:
    cfg = load_config(path)
    if allocator is not None:
        from dataclasses import replace

        cfg = replace(cfg, manipulation=replace(cfg.manipulation, allocator=allocator))
    return cfg


def remove_if_empty(out: Path) -> None:
    """A run refused before it started leaves no empty run directory behind."""
    with contextlib.suppress(OSError):
        out.rmdir()


def _prepare_out(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create ({exc.strerror or exc})") from None
    return out


def open_recorder(out: Path, cfg: MissionConfig, transport: str, mission: Any = None,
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


def open_bus(cfg: MissionConfig, disabled: bool) -> Any | None:
    if disabled or not cfg.bus.enabled:
        return None
    try:
        from gcs.bus import TelemetryBus

        return TelemetryBus(cfg.bus.prefix, listen=list(cfg.bus.listen) or None,
                            connect=list(cfg.bus.connect) or None, security=cfg.bus)
    except Exception as exc:  # noqa: BLE001 - telemetry is optional; say why and go on
        print(f"warning: Zenoh telemetry disabled ({exc})", file=sys.stderr)
        return None


def finish_run(args: argparse.Namespace, cfg: MissionConfig, mission: Any, summary: dict,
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


class Progress:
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
