"""MAVLink 2 signing pieces (asv_interface/signing.py) and the link's use of them, over real UDP."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.signing import (
    KeyFileError,
    SecureMAVLink,
    SigningState,
    generate_key,
    key_from_passphrase,
    key_id,
    now_timestamp,
    read_key_file,
    timestamps_path,
    write_key_file,
)
from gcs.link import VesselLink
from tests.test_link_fakes import FakeAutopilot, poll

pytestmark = pytest.mark.integration


def _pair(key_tx: bytes, key_rx: bytes | None, *, rx_state: SigningState | None = None
          ) -> tuple[SecureMAVLink, SecureMAVLink]:
    tx = SecureMAVLink(None, srcSystem=1, srcComponent=1)
    tx.enable_signing(key_tx, link_id=3)
    rx = SecureMAVLink(None, srcSystem=255, srcComponent=190)
    rx.robust_parsing = True
    if key_rx is not None:
        rx.enable_signing(key_rx, link_id=0, state=rx_state)
    return tx, rx


def _parse(rx: SecureMAVLink, frame: bytes) -> str:
    msgs = rx.parse_buffer(frame) or []
    assert len(msgs) == 1
    return msgs[0].get_type()


def test_passphrase_key_is_sha256_as_mavproxy() -> None:
    assert key_from_passphrase("boat swarm") == hashlib.sha256(b"boat swarm").digest()
    with pytest.raises(ValueError):
        key_from_passphrase("")
    assert len(generate_key()) == 32 and generate_key() != generate_key()


def test_key_file_is_private_and_never_overwritten(tmp_path: Path) -> None:
    key = generate_key()
    p = write_key_file(tmp_path / "k" / "asv1.key", key)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    assert read_key_file(p) == key
    with pytest.raises(KeyFileError, match="exists"):
        write_key_file(p, generate_key())
    assert read_key_file(p) == key
    assert key.hex() not in key_id(key) and len(key_id(key)) == 8
    (tmp_path / "bad.key").write_text("not hex")
    with pytest.raises(KeyFileError, match="not a key file"):
        read_key_file(tmp_path / "bad.key")
    (tmp_path / "zero.key").write_text("00" * 32)
    with pytest.raises(KeyFileError, match="all-zero"):
        read_key_file(tmp_path / "zero.key")
    with pytest.raises(KeyFileError, match="cannot read"):
        read_key_file(tmp_path / "missing.key")


def test_signed_frames_accepted_unsigned_wrong_key_and_replays_dropped_and_counted() -> None:
    key = generate_key()
    tx, rx = _pair(key, key)
    good = tx.heartbeat_encode(11, 3, 0, 0, 4).pack(tx)
    assert _parse(rx, good) == "HEARTBEAT"
    assert _parse(rx, good) == "BAD_DATA"  # the same frame again: a replay
    unsigned = SecureMAVLink(None, srcSystem=1, srcComponent=1)
    assert _parse(rx, unsigned.heartbeat_encode(11, 3, 0, 0, 4).pack(unsigned)) == "BAD_DATA"
    wrong, _ = _pair(generate_key(), None)
    assert _parse(rx, wrong.heartbeat_encode(11, 3, 0, 0, 4).pack(wrong)) == "BAD_DATA"
    radio = unsigned.radio_status_encode(200, 190, 80, 10, 10, 0, 0).pack(unsigned)
    assert _parse(rx, radio) == "RADIO_STATUS"  # a telemetry radio cannot sign
    assert rx.signing_counters() == {"signed_ok": 1, "rejected_unsigned": 1,
                                     "rejected_bad_signature": 1, "rejected_replayed": 1}
    # a frame older than a minute on a stream never seen: a capture from another session
    old, _ = _pair(key, None)
    old.signing.timestamp = now_timestamp() - 120 * 100_000
    assert _parse(rx, old.heartbeat_encode(11, 3, 0, 0, 4).pack(old)) == "BAD_DATA"
    assert rx.rejected_replayed == 2


def test_a_forged_frame_cannot_lock_out_the_real_sender() -> None:
    """pymavlink advances a stream's timestamp before checking the signature: one forged
    frame with a far-future timestamp makes every real frame "old". Ours checks first."""
    key = generate_key()
    tx, rx = _pair(key, key)
    forger, _ = _pair(generate_key(), None)
    forger.signing.link_id = tx.signing.link_id
    forger.signing.timestamp = (1 << 48) - 10
    forged = forger.heartbeat_encode(11, 3, 0, 0, 4).pack(forger)
    real = [tx.heartbeat_encode(11, 3, 0, 0, 4).pack(tx) for _ in range(2)]

    stock = mavlink2.MAVLink(None)
    stock.robust_parsing = True
    stock.signing.secret_key = key
    stock.signing.timestamp = now_timestamp()
    stock.signing.allow_unsigned_callback = lambda *_a: False
    stock.parse_buffer(real[0])
    stock.parse_buffer(forged)
    assert stock.parse_buffer(real[1])[0].get_type() == "BAD_DATA"  # locked out

    assert _parse(rx, real[0]) == "HEARTBEAT"
    assert _parse(rx, forged) == "BAD_DATA"
    assert _parse(rx, real[1]) == "HEARTBEAT"


def test_timestamps_survive_a_restart_so_a_capture_cannot_be_replayed_into_it(
        tmp_path: Path) -> None:
    key = generate_key()
    key_file = write_key_file(tmp_path / "asv1.key", key)
    state = SigningState(key_file)
    tx, rx = _pair(key, key, rx_state=state)
    capture = [tx.heartbeat_encode(11, 3, 0, 0, 4).pack(tx) for _ in range(3)]
    for f in capture:
        assert _parse(rx, f) == "HEARTBEAT"
    rx.signing.timestamp += 5000  # we sent some frames too
    state.save(rx)
    saved = json.loads(timestamps_path(key_file).read_text())
    assert saved["tx"] == rx.signing.timestamp and key.hex() not in timestamps_path(
        key_file).read_text()
    # "restart": a fresh codec from the saved state
    rx2 = SecureMAVLink(None, srcSystem=255, srcComponent=190)
    rx2.robust_parsing = True
    state2 = SigningState(key_file)
    rx2.enable_signing(key, link_id=0, state=state2)
    assert rx2.signing.timestamp > saved["tx"]  # never re-uses a timestamp
    for f in capture:  # the capture of the previous run is rejected after the restart
        assert _parse(rx2, f) == "BAD_DATA"
    assert rx2.rejected_replayed == 3
    assert _parse(rx2, tx.heartbeat_encode(11, 3, 0, 0, 4).pack(tx)) == "HEARTBEAT"


def test_signed_link_drops_an_unsigned_autopilot_and_counts_it() -> None:
    key = generate_key()
    fake = FakeAutopilot(sysid=1)
    link = VesselLink(fake.connection, target_sysid=1, heartbeat_hz=20.0, signing_key=key)
    try:
        poll(lambda: fake.received, what="the link's first heartbeat")
        for _ in range(5):
            fake.send_heartbeat()
        poll(lambda: link.stats().rejected_unsigned >= 5, what="unsigned counted")
        assert not link.heard
        # the fake learns the key: now it is heard
        fake.conn.mav.enable_signing(key, link_id=1)
        poll(lambda: (fake.send_heartbeat() or link.heard), what="signed heartbeat heard")
        s = link.stats()
        assert s.signed and s.rejected_unsigned >= 5 and s.rejected_bad_signature == 0
        # what the GCS sends is signed
        t0 = time.monotonic()
        poll(lambda: any(m.get_type() == "HEARTBEAT" and m.get_signed()
                         for t, m in list(fake.received) if t >= t0), what="signed tx")
    finally:
        link.close()
        fake.close()
