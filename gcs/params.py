"""Parameters of one vehicle over its :class:`gcs.link.VesselLink`.

- :meth:`VesselParams.get`: PARAM_REQUEST_READ, wait for the matching PARAM_VALUE, retry.
- :meth:`VesselParams.set`: PARAM_SET, confirmed by a PARAM_VALUE carrying the new value
  (ArduPilot answers a refused or clamped set with the value it kept: that is a failure).
- :meth:`VesselParams.fetch_all`: PARAM_REQUEST_LIST, collect by ``param_index``, then
  re-request the missing indices one by one until complete or out of time.

All calls block (use them from a worker thread); one parameter transaction at a time.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from asv_interface.mavlink_vocab import MAV_PARAM_TYPE_REAL32
from gcs.link import MAVLinkMessage, VesselLink


@dataclass(frozen=True)
class ParamValue:
    name: str
    value: float
    param_type: int
    index: int
    count: int


@dataclass(frozen=True)
class ParamSetResult:
    name: str
    requested: float
    value: float | None  # what the vehicle reported back (None: no answer)
    ok: bool
    attempts: int


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if not raw or len(raw) > 16:
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters")
    return raw


def _from_msg(m: MAVLinkMessage) -> ParamValue:
    return ParamValue(str(m.param_id), float(m.param_value), int(m.param_type),
                      int(m.param_index), int(m.param_count))


class VesselParams:
    """Read, write and list one vehicle's parameters."""

    def __init__(self, link: VesselLink, *, timeout_s: float = 1.0, retries: int = 3) -> None:
        self.link = link
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self._lock = threading.Lock()
        self.cache: dict[str, ParamValue] = {}

    def _is_value(self, m: MAVLinkMessage) -> bool:
        return m.get_type() == "PARAM_VALUE"

    def get(self, name: str, *, timeout_s: float | None = None) -> ParamValue | None:
        """The parameter's current value, or None if the vehicle never answered."""
        pid = _param_id(name)
        timeout = self.timeout_s if timeout_s is None else timeout_s
        link = self.link
        with self._lock, link.waiter(
                lambda m: self._is_value(m) and str(m.param_id) == name) as w:
            for _ in range(1 + max(0, self.retries)):
                link.send(link.mav.param_request_read_encode(
                    link.target_sysid, link.target_compid, pid, -1))
                m = w.wait(timeout)
                if m is not None:
                    pv = _from_msg(m)
                    self.cache[pv.name] = pv
                    return pv
                if w.interrupted:
                    break
        return None

    def set(self, name: str, value: float, *, param_type: int = MAV_PARAM_TYPE_REAL32,
            timeout_s: float | None = None, rel_tol: float = 1e-6) -> ParamSetResult:
        """PARAM_SET until a PARAM_VALUE confirms ``value`` (float32 tolerance)."""
        pid = _param_id(name)
        timeout = self.timeout_s if timeout_s is None else timeout_s
        link = self.link
        reported: float | None = None
        attempts = 0
        with self._lock, link.waiter(
                lambda m: self._is_value(m) and str(m.param_id) == name) as w:
            for _ in range(1 + max(0, self.retries)):
                attempts += 1
                link.send(link.mav.param_set_encode(
                    link.target_sysid, link.target_compid, pid, float(value), int(param_type)))
                deadline = time.monotonic() + timeout
                while True:
                    m = w.wait(deadline - time.monotonic())
                    if m is None:
                        break
                    pv = _from_msg(m)
                    self.cache[pv.name] = pv
                    reported = pv.value
                    if math.isclose(pv.value, float(value), rel_tol=rel_tol, abs_tol=1e-6):
                        return ParamSetResult(name, float(value), pv.value, True, attempts)
                if w.interrupted:
                    break
        return ParamSetResult(name, float(value), reported, False, attempts)

    def fetch_all(self, *, timeout_s: float = 30.0, idle_s: float = 1.0
                  ) -> dict[str, ParamValue]:
        """All parameters by name (possibly incomplete if ``timeout_s`` ran out)."""
        link = self.link
        by_index: dict[int, ParamValue] = {}
        count: int | None = None
        deadline = time.monotonic() + timeout_s
        with self._lock, link.waiter(self._is_value) as w:
            link.send(link.mav.param_request_list_encode(link.target_sysid, link.target_compid))
            while time.monotonic() < deadline and not w.interrupted:
                m = w.wait(min(idle_s, max(0.0, deadline - time.monotonic())))
                if m is not None:
                    pv = _from_msg(m)
                    count = pv.count
                    if 0 <= pv.index < 0xFFFF:
                        by_index[pv.index] = pv
                    if count is not None and len(by_index) >= count:
                        break
                    continue
                # idle: ask again for what is missing (or for the whole list if nothing came)
                if count is None:
                    link.send(link.mav.param_request_list_encode(link.target_sysid,
                                                                 link.target_compid))
                else:
                    missing = [i for i in range(count) if i not in by_index]
                    for i in missing[:32]:
                        link.send(link.mav.param_request_read_encode(
                            link.target_sysid, link.target_compid, b"", i))
        out = {pv.name: pv for pv in by_index.values()}
        self.cache.update(out)
        return out
