"""A tiny fake ArduPilot peer on real UDP (127.0.0.1, ephemeral port) for the GCS tests.

The fake binds ``udpin:127.0.0.1:0`` (the GCS connects with ``udpout:`` to it, as to a
boat), records everything it receives and answers COMMAND_LONG through per-command
handlers: accept (default), refuse with a STATUSTEXT, or stay silent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from asv_interface.frames import degrees_to_e7
from gcs.link_io import open_mavlink2

pytestmark = pytest.mark.integration


MAV_RESULT_ACCEPTED = 0
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5

Handler = Callable[["FakeAutopilot", Any], None]


def poll(predicate: Callable[[], Any], timeout_s: float = 3.0, what: str = "condition") -> Any:
    """Poll ``predicate`` until it returns something truthy; AssertionError on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = predicate()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


class FakeAutopilot:
    def __init__(self, sysid: int = 1, compid: int = 1, *, mav_type: int = 11,
                 heartbeat_hz: float = 0.0) -> None:
        self.sysid = sysid
        self.compid = compid
        self.mav_type = mav_type
        self.conn = open_mavlink2("udpin:127.0.0.1:0", sysid, compid)
        self.port = self.conn.port.getsockname()[1]
        self.lock = threading.Lock()
        self.received: list[tuple[float, Any]] = []
        self.handlers: dict[int, Handler] = {}
        self.custom_mode = 0
        self.armed = False
        self.origin: tuple[float, float, float] | None = None
        self.param_table: dict[str, float] = {}
        self.param_drop_indices: set[int] = set()  # first PARAM_REQUEST_LIST skips these
        self.heartbeat_hz = heartbeat_hz
        self.silent = False  # stop answering and sending entirely
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    @property
    def connection(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    # --- sending ---------------------------------------------------------------------------
    @property
    def mav(self) -> Any:
        return self.conn.mav

    def send(self, msg: Any) -> None:
        with self._send_lock:
            self.conn.mav.send(msg)

    def send_heartbeat(self, custom_mode: int | None = None, armed: bool | None = None,
                       *, compid: int | None = None) -> None:
        mode = self.custom_mode if custom_mode is None else custom_mode
        arm = self.armed if armed is None else armed
        base = 1 | (128 if arm else 0)
        msg = self.mav.heartbeat_encode(self.mav_type, 3, base, mode, 4)
        if compid is not None:
            with self._send_lock:
                old = self.conn.mav.srcComponent
                self.conn.mav.srcComponent = compid
                self.conn.mav.send(msg)
                self.conn.mav.srcComponent = old
            return
        self.send(msg)

    def send_statustext(self, text: str, severity: int = 4) -> None:
        raw = text.encode()
        if len(raw) <= 50:
            self.send(self.mav.statustext_encode(severity, raw))
            return
        for seq, k in enumerate(range(0, len(raw), 50)):  # MAVLink 2 chunks, id 7
            self.send(self.mav.statustext_encode(severity, raw[k:k + 50], 7, seq))

    def send_global_position(self, lat_deg: float, lon_deg: float, *, hdg_cdeg: int = 65535,
                             vn_mps: float = 0.0, ve_mps: float = 0.0, alt_m: float = 0.0
                             ) -> None:
        self.send(self.mav.global_position_int_encode(
            0, degrees_to_e7(lat_deg), degrees_to_e7(lon_deg), int(alt_m * 1000), 0,
            int(round(vn_mps * 100)), int(round(ve_mps * 100)), 0, hdg_cdeg))

    def send_attitude(self, yaw_rad: float, yawspeed: float = 0.0) -> None:
        self.send(self.mav.attitude_encode(0, 0.0, 0.0, yaw_rad, 0.0, 0.0, yawspeed))

    def send_local_position(self, n: float, e: float, vn: float = 0.0, ve: float = 0.0) -> None:
        self.send(self.mav.local_position_ned_encode(0, n, e, 0.0, vn, ve, 0.0))

    def send_origin(self) -> None:
        assert self.origin is not None
        lat, lon, alt = self.origin
        self.send(self.mav.gps_global_origin_encode(degrees_to_e7(lat), degrees_to_e7(lon),
                                                    int(alt * 1000)))

    def ack(self, cmd: Any, result: int, target_system: int | None = None) -> None:
        tsys = cmd.get_srcSystem() if target_system is None else target_system
        self.send(self.mav.command_ack_encode(cmd.command, result, 0, 0, tsys,
                                              cmd.get_srcComponent()))

    # --- receiving -------------------------------------------------------------------------
    def messages(self, mtype: str | None = None) -> list[Any]:
        with self.lock:
            return [m for _, m in self.received if mtype is None or m.get_type() == mtype]

    def timed(self, mtype: str) -> list[tuple[float, Any]]:
        with self.lock:
            return [(t, m) for t, m in self.received if m.get_type() == mtype]

    def commands(self, command: int | None = None) -> list[Any]:
        return [m for m in self.messages("COMMAND_LONG")
                if command is None or m.command == command]

    def clear(self) -> None:
        with self.lock:
            self.received.clear()

    def wait_for_gcs(self, timeout_s: float = 3.0) -> None:
        poll(lambda: self.messages("HEARTBEAT"), timeout_s, "a GCS heartbeat")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()

    def _loop(self) -> None:
        next_hb = time.monotonic()
        while not self._stop.is_set():
            if self.heartbeat_hz > 0 and self.conn.clients and not self.silent \
                    and time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 1.0 / self.heartbeat_hz
                self.send_heartbeat()
            self.conn.select(0.01)
            while True:
                try:
                    m = self.conn.recv_msg()
                except OSError:
                    break
                if m is None:
                    break
                if m.get_type() == "BAD_DATA":
                    continue
                with self.lock:
                    self.received.append((time.monotonic(), m))
                if self.silent:
                    continue
                try:
                    self._handle(m)
                except Exception as exc:  # pragma: no cover - shows up as a test failure
                    print("fake autopilot handler failed:", exc)

    def _handle(self, m: Any) -> None:
        mtype = m.get_type()
        if mtype == "COMMAND_LONG":
            if m.target_system != self.sysid:
                return
            h = self.handlers.get(int(m.command))
            if h is not None:
                h(self, m)
                return
            self._default_command(m)
        elif mtype == "PARAM_REQUEST_READ":
            names = list(self.param_table)
            if m.param_index >= 0:
                if m.param_index < len(names):
                    self._send_param(names[m.param_index])
            elif m.param_id in self.param_table:
                self._send_param(m.param_id)
        elif mtype == "PARAM_SET":
            if m.param_id in self.param_table and not m.param_id.startswith("RO_"):
                self.param_table[m.param_id] = float(m.param_value)
            if m.param_id in self.param_table:
                self._send_param(m.param_id)
        elif mtype == "PARAM_REQUEST_LIST":
            drop, self.param_drop_indices = self.param_drop_indices, set()
            for i, name in enumerate(self.param_table):
                if i not in drop:
                    self._send_param(name)

    def _send_param(self, name: str) -> None:
        names = list(self.param_table)
        self.send(self.mav.param_value_encode(name.encode(), self.param_table[name], 9,
                                              len(names), names.index(name)))

    def _default_command(self, m: Any) -> None:
        cmd = int(m.command)
        if cmd == 176:
            self.custom_mode = int(m.param2)
        elif cmd == 400:
            self.armed = m.param1 > 0.5
        elif cmd == 512 and int(m.param1) == 49:
            if self.origin is None:
                self.ack(m, MAV_RESULT_FAILED)
                return
            self.ack(m, MAV_RESULT_ACCEPTED)
            self.send_origin()
            return
        self.ack(m, MAV_RESULT_ACCEPTED)


# --- handlers ---------------------------------------------------------------------------------
def refuse(text: str | None = None, result: int = MAV_RESULT_FAILED,
           text_after_ack: bool = False) -> Handler:
    def h(fake: FakeAutopilot, m: Any) -> None:
        if text and not text_after_ack:
            fake.send_statustext(text)
        fake.ack(m, result)
        if text and text_after_ack:
            time.sleep(0.05)
            fake.send_statustext(text)
    return h


def silent() -> Handler:
    def h(fake: FakeAutopilot, m: Any) -> None:
        return None
    return h


def silent_then_accept(n_ignored: int) -> Handler:
    seen = {"n": 0}

    def h(fake: FakeAutopilot, m: Any) -> None:
        seen["n"] += 1
        if seen["n"] > n_ignored:
            fake._default_command(m)
    return h


def test_fake_autopilot_binds_an_ephemeral_port() -> None:
    fake = FakeAutopilot()
    try:
        assert fake.port > 0
        assert fake.connection == f"udpout:127.0.0.1:{fake.port}"
    finally:
        fake.close()
