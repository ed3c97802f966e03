"""Live telemetry over Eclipse Zenoh: JSON messages for dashboards, loggers and tools.

Key expressions (``<prefix>`` defaults to ``swarm``; every key, its payload and rate are
in ``docs/telemetry.md``):

* ``<prefix>/vessel/<name>/state``  one per vessel per tick (:func:`gcs.records.vessel_to_dict`)
* ``<prefix>/object/state``          per tick while the object is known
* ``<prefix>/mission/phase``         per tick: ``{time_s, phase}``
* ``<prefix>/mission/commands``      per tick: ``{time_s, phase, commands: [...]}``
* ``<prefix>/mission/event``         free-form: ``{time_s, kind, **fields}``
* ``<prefix>/mission/status``        per tick: the status table's data
  (:class:`gcs.status_view.StatusBoard`); also a *queryable* answering the latest one
* ``<prefix>/mission/summary``       once, at the end: the mission summary; also a queryable
* ``<prefix>/alive/gcs``             liveliness token while the ground station runs
* ``<prefix>/alive/vessel/<name>``   liveliness token while that vessel's link is healthy

The Zenoh session is configured explicitly, never from Zenoh's defaults (which, in peer
mode, listen on every interface and scout by UDP multicast): peer mode, multicast scouting
off unless asked for, listening only on the given endpoints (default ``tcp/127.0.0.1:7447``,
loopback) and connecting to the given ones. To serve other hosts, pass e.g.
``listen=["tcp/0.0.0.0:7447"]`` on purpose. Port 0 asks the OS for a free port; the
endpoints actually bound are in :attr:`TelemetryBus.locators` (read from the session's
own admin space, which is therefore enabled read-only).

Beyond loopback, Zenoh's own authentication (``security``, a
:class:`asv_interface.config.BusSettings`): TLS (``tls/`` endpoints; certificates and keys by path;
``tls_enable_mtls`` makes peers prove themselves with a certificate of the same CA) and
user/password (``auth_user`` + ``auth_password_file`` to present, ``auth_dictionary_file``
of ``user:password`` lines to check peers against). The password is read from its file
when the session opens and goes only into Zenoh's in-memory config, never into a log, the
MCAP metadata or a published message.

Listening to it (tools, tests): :func:`gcs.bus_subscribe.subscribe`.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from collections.abc import Iterable, Sequence
from types import TracebackType
from typing import Any

from gcs.records import (
    commands_to_list,
    object_to_dict,
    safe_name,
    to_jsonable,
    vessel_to_dict,
)
from gcs.vessel import AddressedCommand, FleetState

log = logging.getLogger(__name__)

DEFAULT_PREFIX = "swarm"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_LISTEN: tuple[str, ...] = (DEFAULT_ENDPOINT,)
CONNECT_TIMEOUT_MS = 2000


class BusError(RuntimeError):
    """Zenoh could not be opened or used (message is one line, fit for a CLI)."""


def _clean_zenoh_error(exc: BaseException) -> str:
    """Zenoh's error text without the Rust source locations, on one line."""
    text = re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", str(exc))
    return " ".join(text.split()) or type(exc).__name__


def _import_zenoh() -> Any:
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - zenoh is a dependency
        raise BusError(f"eclipse-zenoh is not installed ({exc})") from exc
    return zenoh


def zenoh_config(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
    require_connect: bool = False,
    connect_timeout_ms: int = CONNECT_TIMEOUT_MS,
    security: Any = None,
) -> Any:
    """An explicit peer-mode ``zenoh.Config`` (see the module doc)."""
    zenoh = _import_zenoh()
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        conf.insert_json5("listen/exit_on_failure", "true")
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if require_connect and connect:
            # Without a timeout, exit_on_failure makes zenoh.open wait forever.
            conf.insert_json5("connect/exit_on_failure", "true")
            conf.insert_json5("connect/timeout_ms", str(int(connect_timeout_ms)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
        # Read-only admin space: lets us read back the port bound for "...:0".
        conf.insert_json5("adminspace/enabled", "true")
        conf.insert_json5("adminspace/permissions", '{"read": true, "write": false}')
        if security is not None:
            _insert_security(conf, security)
    except BusError:
        raise
    except Exception as exc:  # zenoh.ZError: e.g. a malformed endpoint
        raise BusError(f"bad zenoh configuration: {_clean_zenoh_error(exc)}") from exc
    return conf


_TLS_FIELDS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
               "connect_certificate", "connect_private_key")


def _insert_security(conf: Any, sec: Any) -> None:
    """TLS and user/password settings of a BusSettings-like object into a zenoh.Config."""
    for name in _TLS_FIELDS:
        path = getattr(sec, f"tls_{name}", "")
        if path:
            conf.insert_json5(f"transport/link/tls/{name}", json.dumps(str(path)))
    if getattr(sec, "tls_enable_mtls", False):
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
    user, pw_file = getattr(sec, "auth_user", ""), getattr(sec, "auth_password_file", "")
    if user and pw_file:
        try:
            with open(pw_file, encoding="utf-8") as f:
                password = f.readline().rstrip("\r\n")
        except OSError as exc:
            raise BusError(f"bus.auth_password_file: cannot read ({exc.strerror or exc})") from None
        if not password:
            raise BusError("bus.auth_password_file: empty password")
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    dictionary = getattr(sec, "auth_dictionary_file", "")
    if dictionary:
        conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary)))


def open_session(
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
    require_connect: bool = False,
    security: Any = None,
) -> Any:
    """Open a Zenoh session configured by :func:`zenoh_config`; :class:`BusError` if not."""
    zenoh = _import_zenoh()
    conf = zenoh_config(
        listen=listen,
        connect=connect,
        multicast_scouting=multicast_scouting,
        require_connect=require_connect,
        security=security,
    )
    try:
        return zenoh.open(conf)
    except Exception as exc:
        where = []
        if listen:
            where.append("listen " + ",".join(listen))
        if connect:
            where.append("connect " + ",".join(connect))
        raise BusError(
            f"cannot open zenoh session ({'; '.join(where) or 'no endpoints'}): "
            f"{_clean_zenoh_error(exc)}"
        ) from exc


def session_locators(session: Any, timeout_s: float = 2.0) -> list[str]:
    """The endpoints a session actually listens on (from its admin space)."""
    locators: list[str] = []
    for reply in session.get(f"@/{session.zid()}/*", timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            info = json.loads(reply.ok.payload.to_string())
        except (ValueError, UnicodeDecodeError):
            continue
        locators.extend(info.get("locators", []))
    return locators


def _dumps(payload: Any) -> bytes:
    return json.dumps(payload, separators=(",", ":"), default=repr).encode()


class TelemetryBus:
    """Publishes mission telemetry on Zenoh (see the module doc for keys and config).

    ``enabled=False`` opens nothing and makes every method a no-op (like :class:`NullBus`).
    ``block_on_congestion=True`` makes puts wait for a full transmit queue instead of
    dropping (for replays that must deliver every tick; a live mission should not block).
    ``require_connect=True`` fails (:class:`BusError`) when no ``connect`` endpoint answers.
    """

    def __init__(
        self,
        prefix: str = DEFAULT_PREFIX,
        *,
        listen: Sequence[str] | None = None,
        connect: Sequence[str] | None = None,
        enabled: bool = True,
        multicast_scouting: bool = False,
        block_on_congestion: bool = False,
        require_connect: bool = False,
        security: Any = None,
    ) -> None:
        self.prefix = prefix.strip("/") or DEFAULT_PREFIX
        self.enabled = enabled
        self.listen = list(DEFAULT_LISTEN if listen is None else listen)
        self.connect = list(connect or [])
        self._lock = threading.Lock()
        self._closed = False
        self._session: Any = None
        self._publishers: dict[str, Any] = {}
        self._tokens: dict[str, Any] = {}  # liveliness tokens by key suffix
        self._queryables: list[Any] = []
        self._callback_threads: list[threading.Thread] = []
        self._status: Any = None
        self._summary: Any = None
        if not enabled:
            return
        zenoh = _import_zenoh()
        cc = zenoh.CongestionControl
        self._put_options = {"encoding": zenoh.Encoding.APPLICATION_JSON,
                             "congestion_control": cc.BLOCK if block_on_congestion else cc.DROP}
        # What must not be lost behind a slow subscriber (the per-tick streams may be):
        # events ride a queue of their own (Zenoh keeps one transmit queue per priority), and
        # the end of the run (the summary, the final status) waits for room in the data
        # queue instead of being dropped, so it still arrives after every earlier tick.
        self._suffix_options = {
            "mission/event": {**self._put_options, "priority": zenoh.Priority.INTERACTIVE_HIGH},
            "mission/summary": {**self._put_options, "congestion_control": cc.BLOCK},
        }
        self._final_options = self._suffix_options["mission/summary"]
        self._session = open_session(
            listen=self.listen,
            connect=self.connect,
            multicast_scouting=multicast_scouting,
            require_connect=require_connect,
            security=security,
        )
        try:
            # The fixed keys, declared once; per-vessel ones on first use.
            for suffix in ("object/state", "mission/phase", "mission/commands", "mission/event",
                           "mission/status", "mission/summary"):
                self._publisher(suffix)
            # zenoh-python runs each Python callback on a thread of its own that ends after
            # the undeclare; remember them so close() can wait for them.
            before = set(threading.enumerate())
            self._queryables.append(self._session.declare_queryable(
                self.key("mission/status"), lambda q: self._answer(q, self._status)))
            self._queryables.append(self._session.declare_queryable(
                self.key("mission/summary"), lambda q: self._answer(q, self._summary)))
            self._callback_threads = [t for t in threading.enumerate()
                                      if t not in before and "pyo3" in t.name]
            self._set_token("alive/gcs", True)
        except BaseException:
            self.close()
            raise

    # --- context manager ------------------------------------------------------------------
    def __enter__(self) -> TelemetryBus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- info -----------------------------------------------------------------------------
    @property
    def session(self) -> Any:
        """The underlying ``zenoh.Session`` (None when disabled)."""
        return self._session

    @property
    def locators(self) -> list[str]:
        """Endpoints this bus listens on, with real ports (``[]`` if disabled)."""
        if self._session is None or self._closed:
            return []
        return session_locators(self._session)

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def wait_for_subscribers(self, timeout_s: float, suffix: str = "mission/phase") -> bool:
        """Wait until some subscriber matches ``<prefix>/<suffix>``; False on timeout.

        Zenoh does not keep messages for late subscribers: a tool that must see the first
        messages (a test, a replay) waits here after the subscriber has connected.
        """
        if self._session is None or self._closed:
            return False
        publisher = self._publisher(suffix)
        matched = threading.Event()

        def on_status(status: Any) -> None:
            if status.matching:
                matched.set()

        listener = publisher.declare_matching_listener(on_status)
        try:
            if publisher.matching_status.matching:
                return True
            return matched.wait(timeout_s)
        finally:
            listener.undeclare()

    # --- publishing -----------------------------------------------------------------------
    def publish_tick(
        self, state: FleetState, commands: Iterable[AddressedCommand], phase: str
    ) -> None:
        """Publish one tick: every vessel's state, the object, the phase, the commands."""
        if self._session is None or self._closed:
            return
        t = float(state.time_s)
        for vessel in state.vessels:
            self._put(f"vessel/{safe_name(vessel.name)}/state", vessel_to_dict(vessel))
            self._set_token(f"alive/vessel/{safe_name(vessel.name)}",
                            bool(vessel.link_healthy and vessel.pose_world is not None))
        if state.object is not None:
            self._put("object/state", object_to_dict(state.object))
        self._put("mission/phase", {"time_s": t, "phase": str(phase)})
        self._put(
            "mission/commands",
            {"time_s": t, "phase": str(phase), "commands": commands_to_list(commands)},
        )

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
        """Publish a free-form event on ``<prefix>/mission/event``."""
        if self._session is None or self._closed:
            return
        self._put(
            "mission/event",
            {**to_jsonable(fields), "time_s": float(time_s), "kind": str(kind)},
        )

    def publish_status(self, status: Any, *, final: bool = False) -> None:
        """Publish the status table's data (and keep it for the ``mission/status`` queryable).
        ``final``: the run's last one, which waits for room rather than being dropped."""
        if self._session is None or self._closed:
            return
        self._status = to_jsonable(status)
        self._put("mission/status", self._status, self._final_options if final else None)

    def publish_summary(self, summary: Any) -> None:
        """Publish the mission summary (and keep it for the ``mission/summary`` queryable)."""
        if self._session is None or self._closed:
            return
        self._summary = to_jsonable(summary)
        self._put("mission/summary", self._summary)

    @property
    def alive_tokens(self) -> list[str]:
        """Keys of the liveliness tokens currently declared."""
        return sorted(self.key(k) for k in self._tokens)

    def close(self) -> None:
        """Undeclare tokens, queryables and publishers, close the session. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            publishers, self._publishers = list(self._publishers.values()), {}
            publishers += list(self._tokens.values()) + self._queryables
            self._tokens, self._queryables = {}, []
            session, self._session = self._session, None
        for publisher in publishers:
            try:
                publisher.undeclare()
            except Exception:  # the session may already be gone
                log.debug("undeclare failed", exc_info=True)
        if session is not None:
            session.close()
        for thread in self._callback_threads:
            if thread is not threading.current_thread():
                thread.join(2.0)

    # --- internals ------------------------------------------------------------------------
    def _publisher(self, suffix: str) -> Any:
        publisher = self._publishers.get(suffix)
        if publisher is None:
            with self._lock:
                publisher = self._publishers.get(suffix)
                if publisher is None:
                    if self._session is None:
                        raise BusError("telemetry bus is closed")
                    publisher = self._session.declare_publisher(
                        self.key(suffix),
                        **self._suffix_options.get(suffix, self._put_options),
                    )
                    self._publishers[suffix] = publisher
        return publisher

    def _set_token(self, suffix: str, alive: bool) -> None:
        token = self._tokens.get(suffix)
        if alive and token is None and self._session is not None:
            self._tokens[suffix] = self._session.liveliness().declare_token(self.key(suffix))
        elif not alive and token is not None:
            del self._tokens[suffix]
            token.undeclare()

    def _answer(self, query: Any, payload: Any) -> None:
        try:
            if payload is None:
                query.reply_err(_dumps({"error": "not yet available"}))
            else:
                query.reply(query.key_expr, _dumps(payload), encoding=self._put_options[
                    "encoding"])
        except Exception:  # the querier may be gone
            log.debug("query reply failed", exc_info=True)

    def _put(self, suffix: str, payload: Any, options: dict[str, Any] | None = None) -> None:
        """Through the key's publisher, or (``options``: QoS of this one put) the session."""
        try:
            if options is None:
                self._publisher(suffix).put(_dumps(payload))
            else:
                self._session.put(self.key(suffix), _dumps(payload), **options)
        except BusError:
            raise
        except Exception as exc:
            if self._closed:
                return  # closed from another thread meanwhile
            raise BusError(f"zenoh put on {self.key(suffix)}: {_clean_zenoh_error(exc)}") from exc


class NullBus:
    """A :class:`TelemetryBus` stand-in that publishes nothing (Zenoh disabled)."""

    enabled = False

    def __init__(self, prefix: str = DEFAULT_PREFIX, **_ignored: Any) -> None:
        self.prefix = prefix

    def __enter__(self) -> NullBus:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @property
    def session(self) -> None:
        return None

    @property
    def locators(self) -> list[str]:
        return []

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def wait_for_subscribers(self, timeout_s: float, suffix: str = "mission/phase") -> bool:
        return False

    def publish_tick(
        self, state: FleetState, commands: Iterable[AddressedCommand], phase: str
    ) -> None:
        pass

    def publish_event(self, time_s: float, kind: str, **fields: Any) -> None:
        pass

    def publish_status(self, status: Any, *, final: bool = False) -> None:
        pass

    def publish_summary(self, summary: Any) -> None:
        pass

    @property
    def alive_tokens(self) -> list[str]:
        return []

    def close(self) -> None:
        pass


def make_bus(
    prefix: str = DEFAULT_PREFIX,
    *,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    enabled: bool = True,
    **kwargs: Any,
) -> TelemetryBus | NullBus:
    """A :class:`TelemetryBus`, or a :class:`NullBus` when ``enabled`` is False."""
    if not enabled:
        return NullBus(prefix)
    return TelemetryBus(prefix, listen=listen, connect=connect, **kwargs)
