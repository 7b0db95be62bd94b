"""The live view: every sample under ``rad/**`` on a Foxglove WebSocket server, as recordings hold it.

It is not a ``Processor``: like the recorder it takes raw payloads of every robot and topic and
never decodes a message. One Foxglove channel per Zenoh key (the topic is the key), advertised
when the key is first heard, JSON messages with the recordings' flattened JSON Schemas
(``radrv.record.writer.message_type``, the recorder's own mapping); keys outside the wire contract
get a schemaless JSON channel, as the recorder writes them. Liveliness tokens appear as
``{"alive": true|false}`` on the token's key, as recorded, so the layout reads a live session and a
recording alike.

Zenoh's callback only checks that the payload is JSON (a skip-parse, well under a microsecond) and
hands the bytes to the SDK, whose ``log`` is thread-safe and never waits: it queues a message for
each subscribed client, and a client that falls behind loses its oldest messages
(``message_backlog_size``), not the callback its thread. A payload that is not JSON is counted and
dropped (Foxglove would fail to parse it), its key logged once.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import foxglove
import msgspec
from radrv.errors import RadrvError
from radrv.record import schema
from radrv.record.writer import message_type, raw_handlers
from radrv.runtime import keys
from radrv.runtime.identity import Identity
from radrv.runtime.service import Log, open_session, session_mode
from radrv.runtime.supervise import serve_until_signal

NAME = "foxglove"  # the subcommand, the ready token's service chunk and the secured user
REJECTED_KEYS_KEPT = 100  # keys of bad payloads named in the log, at most (a flood names no more)
_json = msgspec.json.Decoder(msgspec.Raw)  # validates the syntax, builds nothing


def channel_schema(key: str) -> foxglove.Schema | None:
    """The schema a key's channel is advertised with: the recording's; None (schemaless JSON) for
    keys outside the wire contract."""
    cls = message_type(key)
    if cls is None:
        return None
    return foxglove.Schema(name=schema.schema_name(cls), encoding=schema.ENCODING,
                           data=schema.schema_bytes(cls))


class Channels:
    """Foxglove channels of a context by Zenoh key, opened on first sight; forwards and counts."""

    def __init__(self, context: foxglove.Context, log: Log) -> None:
        self.context = context
        self._log = log
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()  # Zenoh may call back on several threads
        self.forwarded = 0
        self.rejected = 0
        self.rejected_keys: list[str] = []

    def __len__(self) -> int:
        return len(self._channels)

    def forward(self, key: str, payload: bytes, log_time_ns: int) -> bool:
        """Send ``payload`` on ``key``'s channel (opened if new); False, counted, if it is not JSON."""
        try:
            _json.decode(payload)
        except msgspec.DecodeError:
            return self._reject(key)
        with self._lock:
            channel = self._channels.get(key) or self._open(key)
            self.forwarded += 1
        channel.log(payload, log_time=log_time_ns)
        return True

    def _open(self, key: str) -> foxglove.Channel:
        found = channel_schema(key)
        channel = foxglove.Channel(key, schema=found, message_encoding=schema.MESSAGE_ENCODING,
                                   context=self.context)
        self._channels[key] = channel
        return channel

    def _reject(self, key: str) -> bool:
        with self._lock:
            self.rejected += 1
            first = key not in self.rejected_keys and len(self.rejected_keys) < REJECTED_KEYS_KEPT
            if first:
                self.rejected_keys.append(key)
        if first:  # once per key, for a bounded number of keys: a flood of them logs no more
            self._log("warning", "not_json", key=key, note="dropped; counted in the stop record")
        return False


class FoxgloveService:
    """Subscribes to ``key_exprs`` (and their liveliness) and serves them on ``ws://host:port``."""

    def __init__(self, key_exprs: Sequence[str], *, host: str, port: int, connect: Sequence[str] = (),
                 log: Log | None = None, identity: Identity | None = None) -> None:
        self.key_exprs = list(key_exprs)
        self.host, self.port = host, port
        self.mode, self.connect = session_mode(connect, ())
        self.log = log or Log(NAME, "*")
        self._identity = identity
        self._server: Any = None
        self._session: Any = None
        self._declared: list[Any] = []
        self._started = 0.0
        self.channels = Channels(foxglove.Context(), self.log)

    @property
    def url(self) -> str:
        """What to open in Foxglove (a wildcard address is reached on this host as localhost)."""
        host = "localhost" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"ws://{host}:{self.port}"

    def start(self) -> None:
        """The server first, then the subscriptions, then the ready token: once ``radrv up`` sees
        the token, everything the robots say reaches the server."""
        try:
            self._server = foxglove.start_server(name="radrv", host=self.host, port=self.port,
                                                 context=self.channels.context)
        except RuntimeError as err:
            raise RadrvError(f"cannot serve Foxglove on {self.host}:{self.port}: {err}") from err
        self.port, self._started = self._server.port, time.monotonic()
        self._session = open_session(self.mode, self.connect, (), self._identity)
        on_sample, on_token = raw_handlers(self.channels.forward)
        self._declared = [self._session.declare_subscriber(k, on_sample) for k in self.key_exprs]
        self._declared += [self._session.liveliness().declare_subscriber(k, on_token, history=True)
                           for k in self.key_exprs]
        self._declared.append(self._session.liveliness().declare_token(keys.ready(NAME)))
        self.log("info", "started", url=self.url, keys=self.key_exprs, mode=self.mode, connect=self.connect)

    def stop(self) -> None:
        """Undeclare first (no more callbacks), then close the session and the server; the counts."""
        for entity in self._declared:
            entity.undeclare()
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._server is not None:
            self._server.stop()
            self._server = None
            seconds = time.monotonic() - self._started
            c = self.channels
            self.log("info", "stopped", forwarded=c.forwarded, rejected=c.rejected, channels=len(c),
                     seconds=round(seconds, 3), per_s=round(c.forwarded / seconds, 1) if seconds else 0.0,
                     rejected_keys=c.rejected_keys)

    def run_until_signal(self) -> int:
        return serve_until_signal(self.start, self.stop, self.log)
