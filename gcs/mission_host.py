"""What the mission's phase mixins (:mod:`gcs.mission_docking`,
:mod:`gcs.mission_manipulation`) may use of :class:`gcs.mission.Mission`, declared once for
the type checker. At run time the class is empty: ``Mission`` holds the state and defines
the methods."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from asv_interface.config import MissionConfig
    from gcs.mission_estimator import ObjectEstimator
    from gcs.mission_phase import Phase
    from gcs.mission_safety import SafetyMonitor
    from gcs.vessel import AddressedCommand, FleetState


class MissionHost:
    """The state and helpers of :class:`gcs.mission.Mission` its phase mixins rely on."""

    if TYPE_CHECKING:
        cfg: MissionConfig
        phase: Phase
        latched_body: list[np.ndarray | None]
        manip_started_s: float | None
        estimator: ObjectEstimator
        safety: SafetyMonitor

        def _fail(self, t: float, reason: str, state: FleetState | None = None,
                  ) -> list[AddressedCommand]: ...
        def _set_phase(self, phase: Phase | str, t: float) -> None: ...
        def _event(self, t: float, kind: str, text: str, vessel: str | None = None,
                   ) -> None: ...
        def _request(self, t: float, i: int, cmd: Any, retry_s: float = ...,
                     ) -> list[AddressedCommand]: ...
