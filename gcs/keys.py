"""``python -m gcs keys``: make MAVLink 2 signing keys and install them on boats.

- ``keys create FILE`` writes a new random key (or, with ``--passphrase-stdin`` /
  ``--passphrase-env VAR``, SHA-256 of a passphrase, as MAVProxy's ``signing setup``) to
  FILE with mode 0600 and prints its key id (a fingerprint, not the key).
- ``keys id FILE`` prints the key id of a key file.
- ``keys install FILE --connection CONN --sysid N`` sends SETUP_SIGNING with the key to
  the boat, then checks that the boat now answers signed with it. The key crosses that
  link in clear: use a link only you can reach (USB, a cable, loopback to a simulator),
  never an open radio. A boat that already has a key only accepts a new one signed with
  the old one (``--current-key OLD``). ArduPilot refuses SETUP_SIGNING while armed.

The passphrase never appears on the command line (it would be visible to every user in
the process list); keys and passphrases are never printed or logged.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from asv_interface.endpoints import check_mavlink_connection
from asv_interface.mavlink_vocab import MSG_ID_HEARTBEAT
from asv_interface.signing import (
    KeyFileError,
    SigningState,
    generate_key,
    key_from_passphrase,
    key_id,
    now_timestamp,
    read_key_file,
    write_key_file,
)


def add_keys_arguments(sub: argparse._SubParsersAction) -> None:
    k = sub.add_parser("keys", help="MAVLink 2 signing keys: create, show id, install on a boat")
    ks = k.add_subparsers(dest="keys_command")
    c = ks.add_parser("create", help="write a new key file (mode 0600)")
    c.add_argument("file", type=Path)
    src = c.add_mutually_exclusive_group()
    src.add_argument("--passphrase-stdin", action="store_true",
                     help="key = SHA-256 of the first line of stdin (MAVProxy-compatible)")
    src.add_argument("--passphrase-env", metavar="VAR",
                     help="key = SHA-256 of the environment variable VAR")
    c.add_argument("--force", action="store_true", help="overwrite an existing file")
    c.set_defaults(func=cmd_keys_create)
    i = ks.add_parser("id", help="print the key id (fingerprint) of a key file")
    i.add_argument("file", type=Path)
    i.set_defaults(func=cmd_keys_id)
    n = ks.add_parser("install", help="install a key on a boat with SETUP_SIGNING")
    n.add_argument("file", type=Path)
    n.add_argument("--connection", required=True,
                   help="a link you trust, e.g. /dev/ttyACM0,115200 or udpout:127.0.0.1:14550")
    n.add_argument("--sysid", type=int, required=True, help="the boat's SYSID_THISMAV")
    n.add_argument("--compid", type=int, default=1)
    n.add_argument("--gcs-sysid", type=int, default=255)
    n.add_argument("--gcs-compid", type=int, default=190)
    n.add_argument("--current-key", type=Path, default=None,
                   help="the key the boat has now (if it already signs)")
    n.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the boat")
    n.set_defaults(func=cmd_keys_install)
    k.set_defaults(func=lambda _a: _usage(k))


def _usage(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def _err(text: str, code: int = 2) -> int:
    print(f"error: {text}", file=sys.stderr)
    return code


def cmd_keys_create(args: argparse.Namespace) -> int:
    if args.passphrase_stdin:
        line = sys.stdin.readline().rstrip("\r\n")
        if not line:
            return _err("--passphrase-stdin: empty passphrase")
        key = key_from_passphrase(line)
    elif args.passphrase_env:
        value = os.environ.get(args.passphrase_env, "")
        if not value:
            return _err(f"--passphrase-env: {args.passphrase_env} is not set or empty")
        key = key_from_passphrase(value)
    else:
        key = generate_key()
    try:
        write_key_file(args.file, key, overwrite=args.force)
    except KeyFileError as exc:
        return _err(str(exc))
    except OSError as exc:
        return _err(f"{args.file}: cannot write ({exc.strerror or exc})")
    print(f"wrote {args.file} (key id {key_id(key)})", file=sys.stderr)
    return 0


def cmd_keys_id(args: argparse.Namespace) -> int:
    try:
        print(key_id(read_key_file(args.file)))
    except KeyFileError as exc:
        return _err(str(exc))
    return 0


def cmd_keys_install(args: argparse.Namespace) -> int:
    from gcs.link import VesselLink

    try:
        key = read_key_file(args.file)
        current = read_key_file(args.current_key) if args.current_key else None
    except KeyFileError as exc:
        return _err(str(exc))
    try:
        check_mavlink_connection(args.connection)
    except ValueError as exc:
        return _err(f"--connection: {exc}")
    if not 1 <= args.sysid <= 254:
        return _err(f"--sysid: must be in 1..254 (got {args.sysid})")
    if not (args.timeout > 0 and args.timeout < 1e6):
        return _err(f"--timeout: must be > 0 (got {args.timeout:g})")
    link = VesselLink(args.connection, target_sysid=args.sysid, target_compid=args.compid,
                      gcs_sysid=args.gcs_sysid, gcs_compid=args.gcs_compid, name="install",
                      signing_key=current)
    try:
        if not link.wait_heard(args.timeout):
            return _err(f"no heartbeat from sysid {args.sysid} on {args.connection}"
                        + (" (does it sign with another key? give --current-key)"
                           if current is None else " (is --current-key right?)"), 1)
        msg = link.mav.setup_signing_encode(args.sysid, args.compid, list(key),
                                            now_timestamp())
        if not link.send(msg):
            return _err("could not send SETUP_SIGNING", 1)
        mav = link.mav
        time.sleep(0.2)
        with link._send_lock:
            mav.enable_signing(key, link_id=0, state=SigningState(args.file))
        before = mav.accepted_signed
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            from gcs.commands import VesselCommands

            VesselCommands(link, timeout_s=0.5, retries=0).request_message(
                MSG_ID_HEARTBEAT, retries=0, statustext_grace_s=0.0)
            if mav.accepted_signed > before:
                print(f"sysid {args.sysid}: signing key {key_id(key)} installed and "
                      "verified (the boat now answers signed)", file=sys.stderr)
                return 0
        texts = [t.text for t in link.telemetry.snapshot(time.monotonic()).status_texts]
        why = f" (boat said: {texts[-1]})" if texts else ""
        return _err(f"sysid {args.sysid} did not answer signed with the new key{why}", 1)
    finally:
        link.close()
