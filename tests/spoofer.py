"""A MAVLink spoofer, run as its own process by the security tests: ``python tests/spoofer.py
SPEC.json``. It plays a stranger on the radio network, on 127.0.0.1 only:

- to every simulated boat: disarm, HOLD, gripper release, PARAM_SET (SYSID_MYGCS, RC3_DZ),
  MANUAL_CONTROL full throttle, a 3.4e38 m/s GUIDED setpoint, SETUP_SIGNING with its own
  key, and GCS heartbeats, each unsigned and signed with a wrong key, from the ground
  station's sysid and from a stranger's;
- to every ground-station socket: the vessel's own sysid saying it is disarmed in HOLD at
  a fake position (and the tracker's saying the object is at the target);
- replays: frames captured earlier on a link (``replay_to_sim`` / ``replay_to_gcs``, hex),
  sent again unchanged.

It prepares everything, prints ``READY``, waits for one line on stdin (a JSON object that
may add ``replay_to_sim`` / ``replay_to_gcs``), then runs for ``duration_s`` wall seconds at
about ``rate_hz`` rounds per second and prints ``SENT <n>`` at the end. (Starting a Python
process costs a second of CPU: the tests start it before the mission, so that cost does
not land in the middle of docking.)
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from asv_interface.mavlink_vocab import (  # noqa: E402
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_MODE,
)
from asv_interface.signing import SecureMAVLink  # noqa: E402

ARM_DISARM, DO_SET_MODE, DO_GRIPPER = (MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE,
                                       MAV_CMD_DO_GRIPPER)
FORCE = ARM_FORCE_MAGIC


def _codecs(sysid: int, compid: int, wrong_key: bytes) -> list[SecureMAVLink]:
    unsigned = SecureMAVLink(None, srcSystem=sysid, srcComponent=compid)
    wrong = SecureMAVLink(None, srcSystem=sysid, srcComponent=compid)
    wrong.enable_signing(wrong_key, link_id=7)
    return [unsigned, wrong]


def _to_boat(mav: SecureMAVLink, target: int) -> list[bytes]:
    msgs = [
        mav.heartbeat_encode(6, 8, 0, 0, 4),
        mav.command_long_encode(target, 1, ARM_DISARM, 0, 0, FORCE, 0, 0, 0, 0, 0),
        mav.command_long_encode(target, 1, DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0),
        mav.command_long_encode(target, 1, DO_GRIPPER, 0, 1, 0, 0, 0, 0, 0, 0),
        mav.set_mode_encode(target, 1, 4),
        mav.param_set_encode(target, 1, b"SYSID_MYGCS", 254.0, 9),
        mav.param_set_encode(target, 1, b"RC3_DZ", 150.0, 9),
        mav.manual_control_encode(target, 0, 0, 1000, 0, 0),
        mav.set_position_target_local_ned_encode(0, target, 1, 1, 3527, 0, 0, 0, 3.4e38,
                                                 -3.4e38, 0, 0, 0, 0, 0, 0),
        mav.setup_signing_encode(target, 1, [7] * 32, 1),
    ]
    return [m.pack(mav) for m in msgs]


def _to_gcs(mav: SecureMAVLink, fake_latlon_e7: tuple[int, int], yaw: float) -> list[bytes]:
    lat, lon = fake_latlon_e7
    msgs = [
        mav.heartbeat_encode(11, 3, 1, 4, 4),  # boat, ArduPilot, HOLD, disarmed
        mav.global_position_int_encode(1000, lat, lon, 0, 0, 0, 0, 0, 65535),
        mav.attitude_encode(1000, 0.0, 0.0, yaw, 0.0, 0.0, 0.0),
        mav.command_ack_encode(ARM_DISARM, 0, 0, 0, 255, 190),
    ]
    return [m.pack(mav) for m in msgs]


def main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    wrong_key = bytes.fromhex(spec["wrong_key_hex"])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sim_ports: dict[str, int] = spec["sim_ports"]
    gcs_ports: dict[str, int] = spec["gcs_ports"]
    sysids: dict[str, int] = spec["sysids"]
    fake = tuple(spec["fake_latlon_e7"])
    boat_frames: list[tuple[int, bytes]] = []
    gcs_frames: list[tuple[int, bytes]] = []
    for sender in (int(spec["gcs_sysid"]), 77):
        for mav in _codecs(sender, 190, wrong_key):
            for name, port in sim_ports.items():
                if name != "tracker":
                    boat_frames += [(port, f) for f in _to_boat(mav, sysids[name])]
    yaw = float(spec.get("fake_yaw_ned", 1.0))
    for name, port in gcs_ports.items():
        for mav in _codecs(sysids[name], 1, wrong_key):
            gcs_frames += [(port, f) for f in _to_gcs(mav, fake, yaw)]
    print("READY", flush=True)
    spec.update(json.loads(sys.stdin.readline() or "{}"))
    replays: list[list[tuple[int, bytes]]] = []  # groups, each sent 32 frames a round
    for name, frames in spec.get("replay_to_sim", {}).items():
        replays.append([(sim_ports[name], bytes.fromhex(h)) for h in frames])
    for name, frames in spec.get("replay_to_gcs", {}).items():
        replays.append([(gcs_ports[name], bytes.fromhex(h)) for h in frames])
    replays = [g for g in replays if g]
    period = 1.0 / float(spec.get("rate_hz", 20.0))
    end = time.monotonic() + float(spec["duration_s"])
    sent = 0
    k = 0
    while time.monotonic() < end:
        tracker_port = gcs_ports.get("tracker")
        batch = {"sim": boat_frames, "gcs": gcs_frames, "none": [],
                 "tracker": [f for f in gcs_frames if f[0] == tracker_port]}.get(
            spec.get("only", ""), boat_frames + gcs_frames)
        for group in replays:
            batch = batch + [group[(k * 32 + j) % len(group)] for j in range(32)]
        for port, frame in batch:
            try:
                sock.sendto(frame, ("127.0.0.1", port))
                sent += 1
            except OSError:
                pass
        k += 1
        time.sleep(period)
    print(f"SENT {sent}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
