"""A MAVLink fuzzer, run as its own process by the fuzz test: ``python tests/fuzzer.py
SPEC.json``. On 127.0.0.1 only, it sends exactly ``count`` datagrams, spread over
``duration_s`` wall seconds, round-robin to the ``targets`` ports:

- random bytes (some starting with a MAVLink 1/2 marker, so the parser gets a header);
- well-formed messages of random types with random field values (NaN, inf, huge, random
  ints), from random sysids including the real ones, unsigned or signed with a wrong key;
- mutations (bit flips, truncations, extensions, spliced pairs) of frames captured on a
  real link (``captures``, hex, given on stdin with the go line);
- out-of-range values of the messages the ground station and the simulator use: ATTITUDE
  yaw NaN, latitude 2e9, setpoints of 3.4e38 m/s, PARAM_SET NaN / -600, commands with NaN
  parameters, MANUAL_CONTROL beyond +-1000 is impossible on the wire, so int16 extremes.

Like the spoofer it prints ``READY``, waits for one JSON line on stdin, then prints
``SENT <n>``. Seeded: the same spec sends the same datagrams.
"""

from __future__ import annotations

import json
import math
import random
import socket
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from asv_interface.signing import SecureMAVLink  # noqa: E402

_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
               "uint16_t": (0, 65535), "int32_t": (-2**31, 2**31 - 1),
               "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
               "uint64_t": (0, 2**64 - 1)}
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 0.0, -0.0, 1e-45)


def _rand_float(rng: random.Random) -> float:
    if rng.random() < 0.4:
        return rng.choice(_SPECIAL_FLOATS)
    return rng.uniform(-1e6, 1e6) if rng.random() < 0.5 else rng.uniform(-10.0, 10.0)


def _rand_value(rng: random.Random, ftype: str, length: int) -> Any:
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(length + 1)))
    if length:
        return [_rand_value(rng, ftype, 0) for _ in range(length)]
    if ftype in ("float", "double"):
        return _rand_float(rng)
    lo, hi = _INT_RANGES.get(ftype, (0, 255))
    return rng.choice((lo, hi, 0, rng.randint(lo, hi)))


def _random_message(rng: random.Random, classes: list[Any]) -> Any:
    cls = rng.choice(classes)
    args = []
    for name, ftype, length in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths,
                                   strict=False):
        del name
        args.append(_rand_value(rng, ftype, length))
    return cls(*args)


def _out_of_range(rng: random.Random, mav: Any, target: int) -> Any:
    nan = math.nan
    return rng.choice([
        lambda: mav.attitude_encode(0, nan, nan, nan, nan, nan, nan),
        lambda: mav.attitude_encode(0, 0.0, 0.0, 1e30, 0.0, 0.0, -1e30),
        lambda: mav.global_position_int_encode(0, 2_000_000_000, -2_000_000_000, 2**31 - 1,
                                               0, 32767, -32768, 0, 40000),
        lambda: mav.local_position_ned_encode(0, nan, math.inf, 1e30, 3.4e38, nan, 0.0),
        lambda: mav.gps_global_origin_encode(2**31 - 1, -2**31, 0),
        lambda: mav.set_position_target_local_ned_encode(0, target, 1, 1, 3527, 0, 0, 0,
                                                         3.4e38, -3.4e38, nan, 0, 0, 0, 0, 0),
        lambda: mav.param_set_encode(target, 1, b"RC3_DZ", -600.0, 9),
        lambda: mav.param_set_encode(target, 1, b"MOT_SLEWRATE", nan, 9),
        lambda: mav.command_long_encode(target, 1, 400, 0, nan, nan, nan, nan, nan, nan, nan),
        lambda: mav.command_long_encode(target, 1, 511, 0, nan, -1e30, 0, 0, 0, 0, 0),
        lambda: mav.command_long_encode(target, 1, 176, 0, 1, 1e30, 0, 0, 0, 0, 0),
        lambda: mav.manual_control_encode(target, -32768, 32767, -32768, 32767, 0),
        lambda: mav.heartbeat_encode(255, 255, 255, 2**32 - 1, 255),
        lambda: mav.statustext_encode(255, b"\xff" * 50, 65535, 255),
        lambda: mav.command_ack_encode(65535, 255, 255, 2**31 - 1, target, 190),
        lambda: mav.setup_signing_encode(target, 1, [255] * 32, 2**64 - 1),
    ])()


def _mutate(rng: random.Random, frame: bytes, other: bytes) -> bytes:
    b = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0 and b:
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 1 and len(b) > 1:
        b = b[:rng.randrange(1, len(b))]
    elif kind == 2:
        b += bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    elif kind == 3:
        b = b[: len(b) // 2] + bytearray(other[len(other) // 2:])
    else:
        b = b + bytearray(other)  # two frames in one datagram
    return bytes(b)


def main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    rng = random.Random(int(spec.get("seed", 10)))
    targets: list[int] = spec["targets"]
    sysids: list[int] = spec["sysids"]
    count = int(spec["count"])
    wrong = SecureMAVLink(None, srcSystem=1, srcComponent=1)
    wrong.enable_signing(bytes(rng.randrange(256) for _ in range(32)), link_id=9)
    plain = SecureMAVLink(None, srcSystem=1, srcComponent=1)
    classes = [c for c in mavlink2.mavlink_map.values() if c.id >= 0]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    print("READY", flush=True)
    spec.update(json.loads(sys.stdin.readline() or "{}"))
    captures = [bytes.fromhex(h) for h in spec.get("captures", [])] or [
        plain.heartbeat_encode(11, 3, 0, 0, 4).pack(plain)]
    per_s = count / max(0.1, float(spec["duration_s"]))
    t0 = time.monotonic()
    sent = 0
    stats = {"random": 0, "message": 0, "mutated": 0, "out_of_range": 0}
    for k in range(count):
        r = rng.random()
        mav = wrong if rng.random() < 0.3 else plain
        mav.srcSystem = rng.choice(sysids + [rng.randrange(256)])
        mav.srcComponent = rng.choice((1, 190, rng.randrange(256)))
        try:
            if r < 0.25:
                n = rng.randint(1, 300)
                data = bytes(rng.randrange(256) for _ in range(n))
                if rng.random() < 0.5:
                    data = bytes([rng.choice((0xFD, 0xFE))]) + data
                kind = "random"
            elif r < 0.55:
                data = _random_message(rng, classes).pack(mav)
                kind = "message"
            elif r < 0.8:
                data = _mutate(rng, rng.choice(captures), rng.choice(captures))
                kind = "mutated"
            else:
                data = _out_of_range(rng, mav, rng.choice(sysids)).pack(mav)
                kind = "out_of_range"
        except Exception:  # a field pymavlink cannot pack: send garbage instead
            data = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
            kind = "random"
        try:
            sock.sendto(data, ("127.0.0.1", targets[k % len(targets)]))
            sent += 1
            stats[kind] += 1
        except OSError:
            pass
        due = t0 + (k + 1) / per_s
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    print(json.dumps(stats), flush=True)
    print(f"SENT {sent}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
