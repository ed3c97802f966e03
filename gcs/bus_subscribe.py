"""Subscribing to the telemetry bus (tools, tests): :func:`subscribe` opens a session that
listens on nothing, connects to the ground station's bus and calls back per message, the
JSON decoded (the keys are in :mod:`gcs.bus` and ``docs/telemetry.md``)."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

from gcs.bus import BusError, _clean_zenoh_error, open_session

log = logging.getLogger(__name__)


def _decode_payload(sample: Any) -> Any:
    raw = sample.payload.to_bytes()
    try:
        return json.loads(raw)
    except ValueError:
        return raw.decode("utf-8", errors="replace")


class Subscription:
    """A session + subscriber from :func:`subscribe`; ``close()`` (or ``with``) ends both."""

    def __init__(self, session: Any, subscriber: Any) -> None:
        self.session = session
        self._subscriber = subscriber
        self._closed = False
        self._lock = threading.Lock()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._subscriber.undeclare()
        finally:
            self.session.close()


def subscribe(
    connect_endpoint: str | Sequence[str],
    key_expr: str,
    callback: Callable[[str, Any], None],
    *,
    require_connect: bool = True,
) -> Subscription:
    """Connect to ``connect_endpoint`` and call ``callback(key, message)`` per sample.

    ``message`` is the decoded JSON (or the text, if not JSON). The callback runs on a
    Zenoh thread; an exception in it is logged, not propagated. This session listens on
    nothing. With ``require_connect`` (default) a dead endpoint is a :class:`BusError`.
    """
    endpoints = [connect_endpoint] if isinstance(connect_endpoint, str) else list(connect_endpoint)
    session = open_session(listen=[], connect=endpoints, require_connect=require_connect)

    def on_sample(sample: Any) -> None:
        try:
            callback(str(sample.key_expr), _decode_payload(sample))
        except Exception:
            log.exception("subscriber callback failed on %s", sample.key_expr)

    try:
        subscriber = session.declare_subscriber(key_expr, on_sample)
    except Exception as exc:
        session.close()
        raise BusError(f"cannot subscribe to {key_expr!r}: {_clean_zenoh_error(exc)}") from exc
    return Subscription(session, subscriber)
