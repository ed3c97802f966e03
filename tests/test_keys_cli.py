"""``python -m gcs keys``: create (random or passphrase), id, install on a boat over a
trusted link with SETUP_SIGNING (against the bundled simulator)."""

from __future__ import annotations

import hashlib
import io
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from asv_interface.config import load_config
from asv_interface.signing import generate_key, key_id, read_key_file, write_key_file
from gcs import cli
from tests.conftest import PAPER_CONFIG, ROOT
from tests.test_link_fakes import poll
from vehicle_sim.mavlink_server import SimulatorServer

pytestmark = pytest.mark.integration


def test_create_from_a_passphrase_on_stdin_matches_mavproxy(tmp_path: Path) -> None:
    out = tmp_path / "asv1.key"
    proc = subprocess.run([sys.executable, "-m", "gcs", "keys", "create", str(out),
                           "--passphrase-stdin"], input="a long boat passphrase\n",
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    key = hashlib.sha256(b"a long boat passphrase").digest()
    assert read_key_file(out) == key
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o600
    assert key.hex() not in proc.stderr + proc.stdout and key_id(key) in proc.stderr
    again = subprocess.run([sys.executable, "-m", "gcs", "keys", "create", str(out)],
                           capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr
    assert read_key_file(out) == key


def test_create_random_and_id(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "k.key"
    assert cli.main(["keys", "create", str(out)]) == 0
    assert cli.main(["keys", "id", str(out)]) == 0
    assert capsys.readouterr().out.strip() == key_id(read_key_file(out))


def test_create_from_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BOAT_PASS", "from the environment")
    assert cli.main(["keys", "create", str(tmp_path / "e.key"), "--passphrase-env",
                     "BOAT_PASS"]) == 0
    assert read_key_file(tmp_path / "e.key") == hashlib.sha256(b"from the environment").digest()
    assert cli.main(["keys", "create", str(tmp_path / "f.key"), "--passphrase-env",
                     "NOT_SET_ANYWHERE"]) == 2


def test_install_on_a_boat_then_it_only_takes_signed_frames(tmp_path: Path) -> None:
    cfg = load_config(PAPER_CONFIG)
    server = SimulatorServer(cfg, speedup=1.0, base_port=0, host="127.0.0.1",
                             startup_delay_s=0.0).start()
    key_file = write_key_file(tmp_path / "asv3.key", generate_key())
    try:
        port = server.ports()["asv3"]
        conn = f"udpout:127.0.0.1:{port}"
        assert cli.main(["keys", "install", str(key_file), "--connection", conn,
                         "--sysid", "3", "--timeout", "10"]) == 0
        assert server.call(lambda: server._endpoints[2].decoder.signing.secret_key) \
            == read_key_file(key_file)
        # a second install without the current key is not heard (the boat now signs)
        other = write_key_file(tmp_path / "other.key", generate_key())
        err = io.StringIO()
        sys_stderr, sys.stderr = sys.stderr, err
        try:
            code = cli.main(["keys", "install", str(other), "--connection", conn,
                             "--sysid", "3", "--timeout", "1.5"])
        finally:
            sys.stderr = sys_stderr
        assert code == 1 and "--current-key" in err.getvalue()
        poll(lambda: server.counters["asv3"]["sig_rejected_unsigned"] > 0)
        # with the current key, the key can be replaced
        assert cli.main(["keys", "install", str(other), "--connection", conn, "--sysid", "3",
                         "--current-key", str(key_file), "--timeout", "10"]) == 0
        assert server.call(lambda: server._endpoints[2].decoder.signing.secret_key) \
            == read_key_file(other)
    finally:
        server.stop()
