"""Delivered / requested telemetry of the simulator (issue 12: "report delivered/requested").

*Requested* is what ground stations asked for: every stream set by
MAV_CMD_SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM (not the default low rates of a fresh
link), its rate integrated over time since the request (until turned off, or a reboot
restores the defaults): in simulation time (the autopilot's clock, which the intervals are
in) and in wall time (what a ground station at ``speedup`` 1 sees; when the simulator
cannot keep up, simulation time slips behind wall time and only this one shows it).
*Delivered* is how many of those streams' messages went out
(:attr:`vehicle_sim.mavlink_endpoint.Endpoint.telemetry_delivered`). No sockets, no clock
of its own: the server passes both times in.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol


class _Streaming(Protocol):
    requested_hz: float
    telemetry_delivered: int


class TelemetryAccount:
    """Requested message counts integrated at each telemetry tick (left sums: the rate in
    force since the previous tick).

    >>> class Ep:
    ...     requested_hz, telemetry_delivered = 0.0, 0
    >>> ep = Ep(); acc = TelemetryAccount()
    >>> acc.update([ep], 0.0, 100.0)
    >>> ep.requested_hz = 40.0
    >>> acc.update([ep], 0.02, 100.02)  # requested during this tick: counted from the next
    >>> ep.telemetry_delivered = 40
    >>> acc.update([ep], 1.02, 102.02)  # one sim second took two wall seconds
    >>> s = acc.snapshot([ep])
    >>> s["requested_sim"], s["requested_wall"], s["delivered"]
    (40.0, 80.0, 40)
    >>> s["delivered_of_requested_sim"], s["delivered_of_requested_wall"]
    (1.0, 0.5)
    """

    def __init__(self) -> None:
        self.requested_sim = 0.0
        self.requested_wall = 0.0
        self._hz = 0.0
        self._sim_s: float | None = None
        self._wall_s: float | None = None

    def update(self, endpoints: Iterable[_Streaming], sim_s: float, wall_s: float) -> None:
        """One telemetry tick at simulation time ``sim_s`` and wall time ``wall_s``."""
        if self._sim_s is not None and self._wall_s is not None and self._hz > 0.0:
            self.requested_sim += self._hz * max(0.0, sim_s - self._sim_s)
            self.requested_wall += self._hz * max(0.0, wall_s - self._wall_s)
        self._hz = sum(ep.requested_hz for ep in endpoints)
        self._sim_s, self._wall_s = sim_s, wall_s

    def snapshot(self, endpoints: Iterable[_Streaming]) -> dict[str, float]:
        """Totals so far and the two ratios (NaN before anything was requested)."""
        delivered = sum(ep.telemetry_delivered for ep in endpoints)
        nan = float("nan")
        return {
            "requested_hz": self._hz,
            "requested_sim": self.requested_sim,
            "requested_wall": self.requested_wall,
            "delivered": delivered,
            "delivered_of_requested_sim": (delivered / self.requested_sim
                                           if self.requested_sim > 0 else nan),
            "delivered_of_requested_wall": (delivered / self.requested_wall
                                            if self.requested_wall > 0 else nan),
        }


__all__ = ["TelemetryAccount"]
