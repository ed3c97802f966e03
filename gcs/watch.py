"""``python -m gcs watch [--connect ENDPOINT]``: the mission's live view from Zenoh alone.

It needs nothing but the ground station's Zenoh endpoint, so it runs on another laptop:
it subscribes to ``<prefix>/**`` and to the liveliness tokens ``<prefix>/alive/**``, asks
the ``<prefix>/mission/status`` queryable for the current status once at start, and draws
the same status table as the ground station (:func:`gcs.status_view.render_status`), the
latest events, which vessels are alive, and the summary when the mission ends.

``--raw`` prints every message as ``<key> <json>`` lines instead (for scripts).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import sys
import threading
import time
from typing import Any

from gcs.bus import DEFAULT_ENDPOINT, DEFAULT_PREFIX, BusError, open_session
from gcs.bus_subscribe import subscribe
from gcs.status_view import WIDTH, LiveView, render_status


class WatchModel:
    """What ``gcs watch`` knows, from bus messages (thread-safe); :meth:`render` draws it."""

    def __init__(self, prefix: str = DEFAULT_PREFIX, events: int = 6) -> None:
        self.prefix = prefix.strip("/")
        self.status: dict[str, Any] | None = None
        self.summary: dict[str, Any] | None = None
        self.events: collections.deque[str] = collections.deque(maxlen=events)
        self.alive: set[str] = set()
        self.messages = 0
        self.changed = threading.Event()
        self._lock = threading.Lock()

    def on_message(self, key: str, message: Any) -> None:
        suffix = key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else key
        with self._lock:
            self.messages += 1
            if suffix == "mission/status" and isinstance(message, dict):
                self.status = message
            elif suffix == "mission/summary" and isinstance(message, dict):
                self.summary = message
            elif suffix == "mission/event" and isinstance(message, dict):
                who = f" {message['vessel']}" if message.get("vessel") else ""
                text = message.get("text", "")
                self.events.append(f"[t={float(message.get('time_s', 0.0)):7.2f} s] "
                                   f"{message.get('kind', '?')}{who}: {text}")
            else:
                return
        self.changed.set()

    def on_alive(self, key: str, alive: bool) -> None:
        suffix = key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else key
        name = suffix.removeprefix("alive/").removeprefix("vessel/")
        with self._lock:
            if alive:
                self.alive.add(name)
            else:
                self.alive.discard(name)
        self.changed.set()

    @property
    def finished(self) -> bool:
        return self.summary is not None

    def render(self, width: int = WIDTH) -> str:
        with self._lock:
            lines: list[str] = []
            if self.status is None:
                lines.append("waiting for the ground station's status ...")
            else:
                lines.append(render_status(self.status, width))
            alive = ", ".join(sorted(self.alive)) or "(none)"
            lines.append(f"alive: {alive}"[:width])
            if self.events:
                lines.append("events:")
                lines += [f"  {e}"[:width] for e in self.events]
            if self.summary is not None:
                s = self.summary
                ok = "SUCCESS" if s.get("success") else f"FAILED ({s.get('failure')})"
                lines.append(f"summary: {ok}"[:width])
                m = s.get("manipulation") or {}
                if m:
                    err = m.get("final_error")
                    err_text = "-" if not err else "[" + ", ".join(f"{x:.3f}" for x in err) + "]"
                    lines.append(f"  settle time {m.get('settle_time_s')} s, final error "
                                 f"{err_text} (m, m, rad)"[:width])
            return "\n".join(lines)


def add_watch_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--connect", "--zenoh-connect", dest="connect", action="append", metavar="ENDPOINT",
        help=f"the ground station's Zenoh endpoint (repeatable; default {DEFAULT_ENDPOINT})")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix (default: swarm)")
    parser.add_argument("--raw", action="store_true",
                        help="print every message as '<key> <json>' lines instead of the table")
    parser.add_argument("--key", default=None,
                        help="with --raw: key expression under the prefix (default **)")
    parser.add_argument("--count", type=int, default=0,
                        help="with --raw: stop after N messages (0: never)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after S seconds (0: never)")
    parser.add_argument("--exit-at-end", action="store_true",
                        help="stop when the mission's summary arrives")


def run_watch(args: argparse.Namespace) -> int:
    endpoints = args.connect or [DEFAULT_ENDPOINT]
    if args.raw:
        return _run_raw(args, endpoints)
    prefix = args.prefix.strip("/")
    model = WatchModel(prefix)
    try:
        sub = subscribe(endpoints, f"{prefix}/**", model.on_message)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    liveliness = None
    try:
        import zenoh

        def on_token(sample: Any) -> None:
            model.on_alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        liveliness = sub.session.liveliness().declare_subscriber(
            f"{prefix}/alive/**", on_token, history=True)
        for reply in sub.session.get(f"{prefix}/mission/status", timeout=2.0):
            if reply.ok is not None:
                model.on_message(f"{prefix}/mission/status",
                                 json.loads(reply.ok.payload.to_bytes()))
    except Exception as exc:  # noqa: BLE001 - the table still works from the stream
        print(f"warning: {exc}", file=sys.stderr)
    print(f"watching {prefix}/** on {', '.join(endpoints)}", file=sys.stderr, flush=True)
    view = LiveView(sys.stdout, refresh_s=0.25, plain_every_s=2.0)
    deadline = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        with sub:
            while True:
                model.changed.wait(0.25)
                model.changed.clear()
                done = args.exit_at_end and model.finished
                view.update(model.render(), force=done)
                if done or (deadline is not None and time.monotonic() >= deadline):
                    break
    except KeyboardInterrupt:
        return 130
    finally:
        if liveliness is not None:
            with contextlib.suppress(Exception):  # the session is closing anyway
                liveliness.undeclare()
    return 0


def _run_raw(args: argparse.Namespace, endpoints: list[str]) -> int:
    """Print live bus messages as ``<key> <json>`` lines until Ctrl-C / --count / --duration."""
    key_expr = f"{args.prefix.strip('/')}/{args.key or '**'}"
    done = threading.Event()
    lock = threading.Lock()
    seen = 0

    def on_message(key: str, message: Any) -> None:
        nonlocal seen
        with lock:
            if done.is_set():
                return
            print(key, json.dumps(message, separators=(",", ":")), flush=True)
            seen += 1
            if args.count and seen >= args.count:
                done.set()
            if args.exit_at_end and key.endswith("/mission/summary"):
                done.set()

    try:
        sub = subscribe(endpoints, key_expr, on_message)
    except BusError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"watching {key_expr} on {', '.join(endpoints)}", file=sys.stderr, flush=True)
    deadline = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        with sub:
            while not done.is_set():
                wait = 0.5 if deadline is None else min(0.5, deadline - time.monotonic())
                if wait <= 0:
                    break
                done.wait(wait)
    except KeyboardInterrupt:
        return 130
    finally:
        done.set()
    return 0


__all__ = ["WatchModel", "add_watch_arguments", "open_session", "run_watch"]
