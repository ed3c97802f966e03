"""The fleet transport over MAVLink: one :class:`gcs.link.VesselLink` per vessel (+ tracker).

Each link is a :class:`gcs.vessel_channel.VesselChannel` (the link, its command jobs and
the ground station's view of that vessel); every link is served by one receive loop
(:class:`gcs.link_hub.LinkHub`, one thread) and the command jobs of all of them by one
small pool (:class:`gcs.command_pool.CommandPool`, ``COMMAND_WORKERS`` threads, more only
while that many ACK waits are in flight); commands become wire actions through
:mod:`gcs.command_codec` (as in-process); the clock is :class:`gcs.mission_clock.MissionClock`.
Implements :class:`gcs.vessel.FleetTransport` for the mission runner:

- :meth:`MavlinkFleetTransport.observe` turns each link's telemetry cache into
  :class:`gcs.vessel.VesselState` (paper frame, via :mod:`gcs.frames` in the cache; all
  vessels at once, :mod:`gcs.fleet_observe`) and the
  tracker's GLOBAL_POSITION_INT + ATTITUDE into an :class:`gcs.vessel.ObjectState`
  (``None`` if the tracker was never heard or is silent > ``object_timeout_s``).
- :meth:`MavlinkFleetTransport.apply`: velocity setpoints and MANUAL_CONTROL throttle are
  sent at once; mode / arm / gripper requests go to that vessel's job queue on the pool
  (in order per vessel; ACK wait, retry and timeout never block the control loop). A
  request equal to one still pending is dropped. Outcomes show up in later states: mode
  and armed from heartbeats, ``latched`` from ACCEPTED gripper ACKs, refusals in
  ``status_text`` and ``ready_to_arm``. A vessel configured with ``has_gripper = false``
  holds on by thrust alone: a grab is not sent, ``latched`` becomes true at once (and
  false on release).
- On first contact and after each reconnect the pool requests GLOBAL_POSITION_INT,
  ATTITUDE and LOCAL_POSITION_NED at ``telemetry_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL) and
  GPS_GLOBAL_ORIGIN (MAV_CMD_REQUEST_MESSAGE, repeated until the vessel has sent one);
  for the tracker GLOBAL_POSITION_INT and ATTITUDE.
- :meth:`MavlinkFleetTransport.advance` sleeps to the next tick deadline (``period_s /
  speedup`` wall s apart, at most one period of catch-up); from ``observe`` to the end of
  ``apply`` the hub serves no socket (:meth:`gcs.link_hub.LinkHub.hold_receive`).
- :meth:`MavlinkFleetTransport.close`: zero throttle and a zero velocity setpoint (a few
  times), HOLD with a bounded ACK wait, then close the links (the gripper left as it is).

Mission time is wall time since construction multiplied by ``speedup`` (for a simulator
running faster than real time). Message intervals are in the autopilot's own clock, which
for the bundled simulator is simulation time: ``telemetry_hz`` per mission second, i.e.
``telemetry_hz * speedup`` per wall second, without scaling the request. Heartbeats go at
``heartbeat_hz * max(1, speedup)`` wall Hz, so a sped-up autopilot's GCS failsafe (timed in
its clock) still sees them often enough.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from asv_interface.config import MissionConfig
from asv_interface.frames import GeodeticOrigin, yaw_ned_from_theta_enu
from asv_interface.mavlink_vocab import MSG_ID_ATTITUDE, MSG_ID_GLOBAL_POSITION_INT
from asv_interface.signing import SigningState, read_key_file
from gcs.command_batch import TickSender
from gcs.command_pool import CommandPool
from gcs.commands import CommandResult, VesselCommands
from gcs.fleet_observe import vessel_states
from gcs.gc_pacing import TickCollector
from gcs.link import LinkStats, VesselLink
from gcs.link_hub import HOLD_FROM_VESSELS, ReceiveHub, default_hub
from gcs.mission_clock import MissionClock
from gcs.params import VesselParams
from gcs.vessel import AddressedCommand, FleetState, ObjectState
from gcs.vessel_channel import (
    MSG_ID_LOCAL_POSITION_NED,
    MSG_ID_SERVO_OUTPUT_RAW,
    VesselChannel,
    servo_closed,
)

log = logging.getLogger(__name__)


TRACKER_NAME = "tracker"
COMMAND_WORKERS = 4  # the pool's threads (vessels' jobs in order, ACK waits in parallel)
COMMAND_WORKERS_MAX = 16  # while more ACK waits than COMMAND_WORKERS are in flight


@dataclass(frozen=True)
class VesselCounters:
    """What the live status table shows per link."""

    name: str
    messages_rx: int
    loss_percent: float
    seconds_since_last: float
    setpoints_sent: int
    manual_controls_sent: int
    reconnects: int


def _signing_kwargs(key_file: str) -> dict[str, Any]:
    """VesselLink keyword arguments for a vessel's key file ("" = unsigned)."""
    if not key_file:
        return {}
    return {"signing_key": read_key_file(key_file), "signing_state": SigningState(key_file)}


class MavlinkFleetTransport:
    """:class:`gcs.vessel.FleetTransport` over one MAVLink link per vessel."""

    plans_off_tick = True  # wall clock: the runner gives the mission a gcs.planner worker

    def __init__(
        self,
        cfg: MissionConfig,
        *,
        speedup: float = 1.0,
        connections: dict[str, str] | None = None,
        tracker_connection: str | None = None,
        object_timeout_s: float = 1.0,
        close_timeout_s: float = 3.0,
        reconnect_silence_s: float = 3.0,
        hub: ReceiveHub | None = None,
    ) -> None:
        if speedup <= 0:
            raise ValueError("speedup must be > 0")
        self.cfg = cfg
        self.speedup = float(speedup)
        self.object_timeout_s = float(object_timeout_s)
        self.close_timeout_s = float(close_timeout_s)
        # per second of the autopilot's clock (= mission time; see the module docstring)
        self.telemetry_request_hz = cfg.gcs.telemetry_hz
        self.world_origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        conns = dict(connections or {})
        unknown = set(conns) - {v.name for v in cfg.vessels}
        if unknown:
            raise ValueError(f"connections: unknown vessel names {sorted(unknown)}")
        g = cfg.gcs
        hb_hz = g.heartbeat_hz * max(1.0, self.speedup)
        self.clock = MissionClock(self.speedup)
        self._last_t = -math.inf
        self._next_deadline: float | None = None
        self._closed = False
        self._close_guard = threading.Lock()
        self._close_done = threading.Event()
        self._closer: int | None = None
        self.vessels: list[VesselChannel] = []
        self.tracker: VesselChannel | None = None
        self.hub = hub if hub is not None else default_hub()
        # the receive hold of a tick (gcs.link_hub), large fleets only: one wall period at most
        self._hold_s = (cfg.mission.control_period_s / self.speedup
                        if len(cfg.vessels) > HOLD_FROM_VESSELS else 0.0)
        self.command_pool = CommandPool(COMMAND_WORKERS, COMMAND_WORKERS_MAX)
        n = len(cfg.vessels)
        try:
            for i, v in enumerate(cfg.vessels):
                conn = (conns.get(v.name) or v.connection
                        or f"udpout:{cfg.sim.host}:{cfg.sim.base_port + i}")
                link = VesselLink(conn, target_sysid=v.sysid, gcs_sysid=g.sysid,
                                  gcs_compid=g.compid, heartbeat_hz=hb_hz, name=v.name,
                                  world_origin=self.world_origin,
                                  reconnect_silence_s=reconnect_silence_s, start=False,
                                  link_id=i, udp_peer=v.udp_peer, hub=self.hub,
                                  **_signing_kwargs(v.signing_key_file))
                self.vessels.append(VesselChannel(
                    self, i, v.name, link, v,
                    (MSG_ID_GLOBAL_POSITION_INT, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED)
                    + ((MSG_ID_SERVO_OUTPUT_RAW,)
                       if v.has_gripper and v.gripper_servo_channel else ()),
                    want_origin=True, pool=self.command_pool))
            tconn = (tracker_connection or cfg.object.tracker_connection
                     or f"udpout:{cfg.sim.host}:{cfg.sim.base_port + n}")
            tlink = VesselLink(tconn, target_sysid=cfg.object.tracker_sysid, gcs_sysid=g.sysid,
                               gcs_compid=g.compid, heartbeat_hz=hb_hz, name=TRACKER_NAME,
                               world_origin=self.world_origin, heartbeat_compid_filter=False,
                               reconnect_silence_s=reconnect_silence_s, start=False,
                               link_id=n, udp_peer=cfg.object.tracker_udp_peer,
                               hub=self.hub, **_signing_kwargs(cfg.object.tracker_signing_key_file))
            self.tracker = VesselChannel(self, n, TRACKER_NAME, tlink, None,
                                    (MSG_ID_GLOBAL_POSITION_INT, MSG_ID_ATTITUDE),
                                    want_origin=False, pool=self.command_pool)
        except Exception:
            for ch in self._channels():
                ch.link.close()
            raise
        self.command_pool.start()
        for ch in self._channels():
            ch.link.start()
        # the cyclic collector runs between ticks (advance), not inside them (gcs.gc_pacing)
        self.gc = TickCollector()
        self.gc.start()

    def _channels(self) -> list[VesselChannel]:
        return self.vessels + ([self.tracker] if self.tracker is not None else [])

    # --- clock (gcs.mission_clock) ------------------------------------------------------------
    def mission_time(self, monotonic_s: float | None = None) -> float:
        """The mission clock at monotonic time ``monotonic_s`` (now by default): see
        :meth:`gcs.mission_clock.MissionClock.mission_time`."""
        return self.clock.mission_time(monotonic_s)

    def advance(self, period_s: float) -> None:
        """Sleep until the next tick deadline (period_s of mission time after the last)."""
        p = max(0.0, period_s) / self.speedup
        now = time.monotonic()
        target = (now if self._next_deadline is None else self._next_deadline) + p
        if target < now - p:  # late by more than a period: drop the debt
            target = now - p
        self._next_deadline = target
        if self.gc.between_ticks(target - now) is not None:
            now = time.monotonic()
        if target > now:
            time.sleep(target - now)

    # --- FleetTransport ----------------------------------------------------------------------
    def observe(self) -> FleetState:
        self.hub.hold_receive(self._hold_s)  # until the end of apply
        now = time.monotonic()
        t = max(self.mission_time(now), self._last_t)  # never backwards
        self._last_t = t
        states = vessel_states(self.vessels, now, t, clock=self.clock, speedup=self.speedup,
                               link_timeout_s=self.cfg.gcs.link_timeout_s)
        return FleetState(time_s=t, vessels=states, object=self._object_state(now))

    def gripper_states(self) -> list[bool | None]:
        """Each vessel's gripper as this ground station knows it: from its own ACCEPTED
        grab / release, else from the gripper servo's output; None: not known yet."""
        out: list[bool | None] = []
        for ch in self.vessels:
            with ch.lock:
                if ch.gripper_commanded or (ch.vcfg is not None and not ch.vcfg.has_gripper):
                    out.append(ch.latched)
                    continue
            out.append(servo_closed(ch.link.telemetry.snapshot(time.monotonic())
                                     .servo_outputs_us, ch.vcfg))
        return out

    def _object_state(self, now: float) -> ObjectState | None:
        if self.tracker is None:
            return None
        snap = self.tracker.link.telemetry.snapshot(now)
        pose = snap.pose_world
        if pose is None or snap.position_time is None:
            return None
        if now - snap.position_time > self.object_timeout_s:
            return None
        vel = snap.velocity_world_mps if snap.velocity_world_mps is not None else np.zeros(2)
        rate = snap.yaw_rate_enu_radps or 0.0
        t_pose = (self.tracker.vehicle_time_s() if self.speedup > 1.0 else None)
        if t_pose is None:
            t_pose = self.mission_time(snap.position_time)
        return ObjectState(time_s=t_pose, pose_world=pose,
                           velocity_world=np.array([vel[0], vel[1], rate]), source="tracker")

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        """Each command through :func:`gcs.command_codec.encode`, then executed as its wire
        action: setpoints and throttle sent at once, acknowledged commands queued to the
        vessel's job queue (an equal one still pending is dropped)."""
        sender = self.__dict__.get("_tick_sender")
        try:
            if not self._closed:
                if sender is None:  # gcs.command_batch: the tick's setpoints in one pass
                    sender = self._tick_sender = TickSender(self.vessels)
                sender.apply(commands)
        finally:
            self.hub.release_receive()

    def close(self) -> None:
        """Zero throttle, HOLD (bounded ACK wait), close links. Idempotent, signal-safe."""
        if not self._close_guard.acquire(blocking=False):
            # someone is closing (or has closed); wait for it unless it is us (signal path)
            if not self._close_done.is_set() and not self._closing_here():
                self._close_done.wait(self.close_timeout_s + 3.0)
            return
        self._closer = threading.get_ident()
        self._closed = True
        try:
            self._safe_stop()
        finally:
            for ch in self._channels():
                ch.link.close()
            self.gc.stop()
            self._close_done.set()

    def _closing_here(self) -> bool:
        return self._closer == threading.get_ident()

    def _safe_stop(self) -> None:
        channels = self._channels()
        for ch in channels:
            ch.stop()
        for k in range(3):
            for ch in self.vessels:
                ch.commands.send_manual_control(0)
                # a boat still in GUIDED: stop on its own heading (a zero velocity vector
                # would turn it north until HOLD lands)
                pose = ch.link.telemetry.snapshot(time.monotonic()).pose_world
                if pose is not None:
                    ch.commands.send_heading_speed_ned(yaw_ned_from_theta_enu(float(pose[2])),
                                                       0.0)
            if k < 2:
                time.sleep(0.03)
        deadline = time.monotonic() + self.close_timeout_s
        per_try = max(0.2, min(self.cfg.gcs.command_timeout_s, self.close_timeout_s / 2.5))
        results: dict[str, CommandResult] = {}
        results_lock = threading.Lock()

        def hold(ch: VesselChannel) -> None:
            r = ch.commands.set_mode("HOLD", timeout_s=per_try, retries=1,
                                     lock_timeout_s=per_try, urgent=True)
            with results_lock:  # a thread outliving the join below may still write
                results[ch.name] = r

        threads = []
        for ch in self.vessels:
            if not ch.link.heard:
                continue
            th = threading.Thread(target=hold, args=(ch,), name=f"gcs-hold-{ch.name}",
                                  daemon=True)
            th.start()
            threads.append(th)
        for th in threads:
            th.join(max(0.0, deadline - time.monotonic()))
        with results_lock:  # a copy under a new name: ``hold`` keeps writing the original
            answered = dict(results)
        for name, r in answered.items():
            log.log(logging.INFO if r.accepted else logging.WARNING, "%s: HOLD on close: %s",
                    name, r.describe())
        self.hold_results = answered  # issue 9: the status table's final modes
        self.command_pool.shutdown(max(0.05, deadline - time.monotonic()))

    # --- status / helpers --------------------------------------------------------------------
    def counters(self) -> dict[str, VesselCounters]:
        """Per link (vessels, then the tracker): traffic and health counters."""
        out = {}
        for ch in self._channels():
            s = ch.link.stats()
            out[ch.name] = VesselCounters(
                name=ch.name, messages_rx=s.messages_rx, loss_percent=s.loss_percent,
                seconds_since_last=s.seconds_since_last,
                setpoints_sent=ch.commands.setpoints_sent,
                manual_controls_sent=ch.commands.manual_controls_sent,
                reconnects=s.reconnects)
        return out

    def link_stats(self) -> dict[str, dict[str, Any]]:
        """:meth:`counters` as plain dicts for the live status table (``loss_pct`` etc.)."""
        out: dict[str, dict[str, Any]] = {}
        for ch in self._channels():
            s: LinkStats = ch.link.stats()
            out[ch.name] = {
                "connected": s.connected,
                "messages_rx": s.messages_rx,
                "messages_lost": s.messages_lost,
                "loss_pct": s.loss_percent,
                "seconds_since_last": s.seconds_since_last,
                "reconnects": s.reconnects,
                "messages_tx": s.messages_tx,
                "setpoints_sent": ch.commands.setpoints_sent,
                "manual_controls_sent": ch.commands.manual_controls_sent,
                "signed": s.signed,
                "rejected_unsigned": s.rejected_unsigned,
                "rejected_bad_signature": s.rejected_bad_signature,
                "rejected_replayed": s.rejected_replayed,
                "other_systems_rx": s.other_systems_rx,
                "foreign_address_rx": s.foreign_address_rx,
                "telemetry_rejected": s.telemetry_rejected,
            }
        return out

    def wait_for_links(self, timeout_s: float, *, include_tracker: bool = True,
                       require_pose: bool = False) -> list[str]:
        """Poll until every link has been heard (and has a pose); the names still missing."""
        deadline = time.monotonic() + timeout_s
        while True:
            missing = []
            for ch in self._channels():
                if ch is self.tracker and not include_tracker:
                    continue
                ok = ch.link.heard
                if ok and require_pose:
                    ok = ch.link.telemetry.snapshot(time.monotonic()).pose_world is not None
                if not ok:
                    missing.append(ch.name)
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.02)

    def link(self, name: str) -> VesselLink:
        return self._channel(name).link

    def vessel_commands(self, name: str) -> VesselCommands:
        """Blocking command API of one vessel (for tools; not from the control loop)."""
        return self._channel(name).commands

    def vessel_params(self, name: str) -> VesselParams:
        return self._channel(name).params

    def read_safety_params(self, names: Sequence[str], *, link_timeout_s: float | None = None
                           ) -> dict[str, dict[str, float | None]]:
        """Each vessel's parameters ``names`` read over its link (PARAM_REQUEST_READ with
        retries, all vessels at once), after waiting up to ``link_timeout_s`` (default
        ``gcs.arm_timeout_s``) for the links; None for a parameter that never came back,
        and for every parameter of a vessel never heard (the pre-flight check,
        gcs/preflight.py)."""
        wait = self.cfg.gcs.arm_timeout_s if link_timeout_s is None else link_timeout_s
        self.wait_for_links(wait, include_tracker=False)

        def read(ch: VesselChannel) -> dict[str, float | None]:
            if not ch.link.heard:
                return dict.fromkeys(names)
            # a lossy radio: more tries than a command gets (10 tries through 20 % loss
            # each way fail once in ~25000 reads), still bounded
            params = VesselParams(ch.link, timeout_s=self.cfg.gcs.command_timeout_s,
                                  retries=max(9, self.cfg.gcs.command_retries))
            out: dict[str, float | None] = {}
            for n in names:
                pv = params.get(n)
                out[n] = None if pv is None else pv.value
            return out

        results: dict[str, dict[str, float | None]] = {}
        threads = [threading.Thread(target=lambda ch=ch: results.__setitem__(ch.name, read(ch)),
                                    name=f"gcs-params-{ch.name}", daemon=True)
                   for ch in self.vessels]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        return {ch.name: results.get(ch.name, dict.fromkeys(names)) for ch in self.vessels}

    def last_command_result(self, name: str) -> CommandResult | None:
        return self._channel(name).last_result

    def _channel(self, name: str) -> VesselChannel:
        for ch in self._channels():
            if ch.name == name:
                return ch
        raise KeyError(name)

    def __enter__(self) -> MavlinkFleetTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

