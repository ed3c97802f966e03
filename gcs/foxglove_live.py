"""The live Foxglove view: the mission's Foxglove channels over Foxglove's WebSocket protocol.

``python -m gcs demo --foxglove`` (or ``run``/``simulate``; or ``[foxglove] enabled = true``
in the config) starts ``foxglove-sdk``'s WebSocket server while the mission runs and logs
on it the same ``/tf``, ``/scene``, ``/fix/*`` and ``/log`` messages the recording gets
(:mod:`gcs.foxglove_scene`), and the JSON ``/vessel/<name>/state``, ``/object/state`` and
``/mission/events`` channels (for the Plot and Raw Messages panels). In the Foxglove app:
*Open connection* -> *Foxglove WebSocket* -> ``ws://HOST:8765``.

The server binds ``127.0.0.1`` by default (``[foxglove] host`` to serve another machine,
on purpose); port 0 picks a free one (:attr:`FoxgloveLive.port`).
It uses its own ``foxglove.Context``, so nothing else in the process logs to it.
"""

from __future__ import annotations

import contextlib
import json
import threading
from typing import Any

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class FoxgloveLiveError(RuntimeError):
    """The server could not start (message is one line)."""


class FoxgloveLive:
    """A running Foxglove WebSocket server; :meth:`log` sends a ``foxglove.messages`` object."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 name: str = "swarm-gcs") -> None:
        import foxglove

        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        try:
            self._server = foxglove.start_server(name=name, host=host, port=int(port),
                                                 context=self._context)
        except Exception as exc:
            raise FoxgloveLiveError(f"cannot start the Foxglove server on {host}:{port}: "
                                    f"{exc}") from exc
        self.host = host

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def log(self, topic: str, message: Any, log_time_ns: int | None = None) -> None:
        if self._closed:
            return
        channel = self._channels.get(topic)
        if channel is None:
            with self._lock:
                channel = self._channels.get(topic)
                if channel is None:
                    channel = self._foxglove.Channel(
                        topic, schema=message.get_schema(), message_encoding="protobuf",
                        context=self._context)
                    self._channels[topic] = channel
        channel.log(bytes(message.encode()), log_time=log_time_ns)

    def log_json(self, topic: str, schema: dict[str, Any], payload: bytes,
                 log_time_ns: int | None = None) -> None:
        """Send one JSON message (``payload``, encoded) on a channel with a JSON Schema."""
        if self._closed:
            return
        channel = self._channels.get(topic)
        if channel is None:
            with self._lock:
                channel = self._channels.get(topic)
                if channel is None:
                    channel = self._foxglove.Channel(
                        topic, schema=self._foxglove.Schema(
                            name=str(schema.get("title", topic)), encoding="jsonschema",
                            data=json.dumps(schema).encode()),
                        message_encoding="json", context=self._context)
                    self._channels[topic] = channel
        channel.log(payload, log_time=log_time_ns)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for channel in self._channels.values():
            with contextlib.suppress(Exception):  # stopping anyway
                channel.close()
        self._server.stop()

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
