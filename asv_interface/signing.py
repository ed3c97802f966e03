"""MAVLink 2 message signing: keys, key files, persisted timestamps, a stricter verifier.

The signing protocol itself is pymavlink's (``MAVLink.signing``): a 32-byte secret key, a
48-bit timestamp in 10 us units since 2015-01-01, a link id, and the first 6 bytes of
SHA-256(key + header + payload + CRC + link id + timestamp) appended to every frame. This
module adds what a ground station needs around it:

- keys: :func:`key_from_passphrase` (SHA-256 of the passphrase, as MAVProxy's
  ``signing setup`` does, so a boat set up from MAVProxy or Mission Planner with the same
  passphrase interoperates), :func:`generate_key` (random), and key files holding the key
  as 64 hex digits, written with mode 0600 (:func:`write_key_file`, :func:`read_key_file`).
  A key is never logged: :func:`key_id` gives a short fingerprint for messages.
- :class:`SigningState`: the timestamps a link must not go back on, persisted next to
  the key file (``<key file>.timestamps.json``): our own transmit timestamp (so a restart
  never re-uses a timestamp a capture could replay) and the last timestamp accepted per
  incoming stream (link id, sysid, compid), so a capture of the previous run replayed
  right after a restart is still "old".
- :class:`SecureMAVLink`: pymavlink's codec with the signature checked *before* the
  stream's timestamp is advanced (pymavlink advances it first, so one forged frame with
  a huge timestamp would lock the real sender out), and with counters per reason:
  ``unsigned``, ``bad_signature`` (wrong key or mangled), ``replayed`` (timestamp not newer
  than the stream's last, or a new stream more than a minute older than our clock).

Unsigned frames are accepted only for :data:`UNSIGNED_OK_MSG_IDS` (RADIO_STATUS and RADIO,
which a telemetry radio injects and cannot sign; ArduPilot accepts the same two).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import struct
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

KEY_LEN = 32
EPOCH_2015_S = 1420070400
#: a new stream may start at most this far (10 us units) behind our clock: one minute
NEW_STREAM_WINDOW = 6000 * 1000
UNSIGNED_OK_MSG_IDS = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
                                 mavlink2.MAVLINK_MSG_ID_RADIO})
TIMESTAMP_MAX = (1 << 48) - 1


class KeyFileError(ValueError):
    """A key file is missing, unreadable or does not hold a 32-byte key."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key for a passphrase: SHA-256 of its UTF-8 bytes (MAVProxy's rule).

    >>> key_from_passphrase("correct horse").hex()[:16]
    '4104d36f8da2c254'
    """
    if not passphrase:
        raise ValueError("passphrase: must not be empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def generate_key() -> bytes:
    """A random 32-byte key (from the OS's CSPRNG)."""
    return secrets.token_bytes(KEY_LEN)


def key_id(key: bytes) -> str:
    """A short public fingerprint of a key (for logs and messages; reveals nothing).

    >>> key_id(bytes(32))
    '534b09f8'
    """
    return hashlib.sha256(b"swarm-gcs key id" + bytes(key)).hexdigest()[:8]


def now_timestamp(now_s: float | None = None) -> int:
    """The signing timestamp for a wall-clock time: 10 us units since 2015-01-01 UTC.

    >>> now_timestamp(EPOCH_2015_S + 1.0)
    100000
    """
    t = time.time() if now_s is None else now_s
    return int(max(0.0, t - EPOCH_2015_S) * 100_000)


def write_key_file(path: str | Path, key: bytes, *, overwrite: bool = False) -> Path:
    """Write ``key`` as 64 hex digits to a new file readable only by its owner."""
    p = Path(path)
    if len(key) != KEY_LEN:
        raise KeyFileError(f"{p}: a key is {KEY_LEN} bytes (got {len(key)})")
    p.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(p, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"{p}: exists (refusing to overwrite a key)") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(key.hex() + "\n")
    with contextlib.suppress(OSError):
        os.chmod(p, 0o600)
    return p


def read_key_file(path: str | Path) -> bytes:
    """The key in a key file (64 hex digits, surrounding whitespace ignored)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot read key file ({exc.strerror or exc})") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        raise KeyFileError(f"{p}: not a key file (expected {2 * KEY_LEN} hex digits)") from None
    if len(key) != KEY_LEN:
        raise KeyFileError(f"{p}: not a key file (expected {2 * KEY_LEN} hex digits)")
    if key == bytes(KEY_LEN):
        raise KeyFileError(f"{p}: the all-zero key disables signing; not a usable key")
    return key


def timestamps_path(key_file: str | Path) -> Path:
    p = Path(key_file)
    return p.with_name(p.name + ".timestamps.json")


class SigningState:
    """Timestamps of one signed link, loaded from and saved next to its key file."""

    def __init__(self, key_file: str | Path | None) -> None:
        self.path = timestamps_path(key_file) if key_file else None
        self.tx = 0
        self.streams: dict[tuple[int, int, int], int] = {}
        self._lock = threading.Lock()
        if self.path is not None and self.path.exists():
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
                self.tx = int(data.get("tx", 0))
                for k, v in dict(data.get("streams", {})).items():
                    link, sysid, compid = (int(x) for x in str(k).split(":"))
                    self.streams[(link, sysid, compid)] = int(v)
            except (OSError, ValueError, TypeError):
                # a damaged file must not stop the mission: start from the clock, which is
                # monotonic enough across restarts unless the clock itself went back
                self.tx, self.streams = 0, {}

    def initial_timestamp(self) -> int:
        """Our first transmit timestamp: the clock, never at or below the last one used."""
        return min(TIMESTAMP_MAX, max(now_timestamp(), self.tx + 1))

    def save(self, mav: Any) -> None:
        """Persist the codec's current timestamps (atomic replace; errors ignored)."""
        if self.path is None:
            return
        sig = mav.signing
        with self._lock:
            self.tx = int(sig.timestamp)
            self.streams = dict(sig.stream_timestamps)
            data = {"tx": self.tx,
                    "streams": {f"{a}:{b}:{c}": int(v) for (a, b, c), v in self.streams.items()}}
            tmp = self.path.with_name(self.path.name + ".tmp")
            with contextlib.suppress(OSError):
                tmp.write_text(json.dumps(data) + "\n", encoding="utf-8")
                os.replace(tmp, self.path)


class SecureMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 codec with a stricter signature check and reject counters."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rejected_unsigned = 0
        self.rejected_bad_signature = 0
        self.rejected_replayed = 0
        self.accepted_signed = 0
        self._verdict = "unsigned"

    def decode(self, msgbuf: bytearray) -> Any:
        self._verdict = "unsigned"
        return super().decode(msgbuf)

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        sig = self.signing
        assert sig.secret_key is not None
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        digest = hashlib.sha256(bytes(sig.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
        if not secrets.compare_digest(digest, bytes(msgbuf[-6:])):
            self._verdict = "bad"
            return False
        key = (link_id, srcSystem, srcComponent)
        last = sig.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                self._verdict = "replay"
                return False
        elif timestamp + NEW_STREAM_WINDOW < sig.timestamp:
            self._verdict = "replay"
            return False
        sig.stream_timestamps[key] = timestamp
        sig.timestamp = max(sig.timestamp, timestamp)
        self.accepted_signed += 1
        self._verdict = "ok"
        return True

    def _allow_unsigned(self, _mav: Any, msg_id: int) -> bool:
        if self._verdict == "unsigned" and msg_id in UNSIGNED_OK_MSG_IDS:
            return True
        if self._verdict == "bad":
            self.rejected_bad_signature += 1
        elif self._verdict == "replay":
            self.rejected_replayed += 1
        else:
            self.rejected_unsigned += 1
        return False

    def enable_signing(self, key: bytes, *, link_id: int, state: SigningState | None = None,
                       sign_outgoing: bool = True) -> None:
        """Sign what this codec packs and accept only frames signed with ``key``."""
        if len(key) != KEY_LEN:
            raise ValueError(f"signing key: {KEY_LEN} bytes needed")
        sig = self.signing
        sig.secret_key = bytes(key)
        sig.sign_outgoing = sign_outgoing
        sig.link_id = int(link_id) & 0xFF
        sig.timestamp = state.initial_timestamp() if state is not None else now_timestamp()
        sig.stream_timestamps = dict(state.streams) if state is not None else {}
        sig.allow_unsigned_callback = self._allow_unsigned

    def disable_signing(self) -> None:
        sig = self.signing
        sig.secret_key = None
        sig.sign_outgoing = False
        sig.allow_unsigned_callback = None
        sig.timestamp = 0

    @property
    def signing_enabled(self) -> bool:
        return self.signing.secret_key is not None

    def advance_timestamp(self) -> None:
        """Bring the transmit timestamp up to the clock (never back)."""
        if self.signing.secret_key is not None:
            self.signing.timestamp = max(int(self.signing.timestamp), now_timestamp())

    def signing_counters(self) -> dict[str, int]:
        return {
            "signed_ok": self.accepted_signed,
            "rejected_unsigned": self.rejected_unsigned,
            "rejected_bad_signature": self.rejected_bad_signature,
            "rejected_replayed": self.rejected_replayed,
        }
