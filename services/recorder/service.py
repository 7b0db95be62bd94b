"""The recorder service: every sample under its key expressions goes to an MCAP file, losslessly.

It is not a ``Processor``: it takes raw payloads of every robot and topic (``rad/**``), including
keys outside the wire contract, and never decodes more than a message's stamp. Zenoh's callback only
appends to the ``QueuedWriter``'s queue; compression and disk writes happen on the writer thread.
Liveliness tokens under the same key expressions are recorded too (``{"alive": true|false}`` on the
token's key), so a replay knows when each service could hear what. Whenever a service's token
appears, and for every service already running when the recording starts, the service's state
(``ServiceState``: its snapshot and the last samples it took and published) is asked for and
recorded on its state key, so a replay can start it where it was. At the end the verifier artifacts
of the configuration are attached, so the file replays exactly.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import msgspec
from radrv.record.artifacts import attach_artifacts
from radrv.record.writer import FLUSH_INTERVAL_S, Liveliness, QueuedWriter, SessionWriter, raw_handlers
from radrv.ros2.codec import BagChannel
from radrv.runtime import keys
from radrv.runtime.config import Config
from radrv.runtime.identity import Identity
from radrv.runtime.service import Log, open_session, session_mode
from radrv.runtime.supervise import serve_until_signal

# Before asking a service for its state: for the services that ran first, samples routed before our
# subscriptions reached the router are handled by then, so a snapshot holds nothing the file does not;
# for one that appears, the samples routed to it before its token (recorded before it) are taken by
# then, on the callback threads that may lag its queryable's, so a replay need not hand them over.
JOIN_SETTLE_S = 0.3
STATE_TIMEOUT_S = 2.0


class RecorderService:
    """Subscribes to ``key_exprs`` on a Zenoh session and writes what arrives to ``output``."""

    def __init__(
        self,
        output: str,
        key_exprs: Sequence[str],
        *,
        metadata: Mapping[str, Mapping[str, str]],
        config: Config | None = None,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        flush_interval_s: float = FLUSH_INTERVAL_S,
        log: Log | None = None,
        identity: Identity | None = None,
        foreign_keys: Sequence[str] = (),
        foreign: Callable[[str], BagChannel | None] | None = None,
    ) -> None:
        """``foreign_keys``: a ROS 2 robot's keys to record too, each as ``foreign`` says (its ROS
        topic, type and definition: ``RosCodec.recorded``)."""
        self.output = output
        self.key_exprs = list(key_exprs)
        self.foreign_keys, self._foreign = list(foreign_keys), foreign
        self.mode, self.connect = session_mode(connect, listen)
        self.listen = list(listen)
        self.log = log or Log("recorder", "-")
        self._metadata = metadata
        self._config = config
        self._flush_interval_s = flush_interval_s
        self._identity = identity
        self._queue: QueuedWriter | None = None
        self._session: Any = None
        self._declared: list[Any] = []
        self._asks: queue.SimpleQueue[tuple[str, float] | None] = queue.SimpleQueue()  # (token, not before)
        self._asker: threading.Thread | None = None
        self.states = 0  # state records written

    @property
    def received(self) -> int:
        return self._queue.writer.count if self._queue else 0

    def start(self) -> None:
        self._session = open_session(self.mode, self.connect, self.listen, self._identity)
        writer = SessionWriter(self.output, foreign=self._foreign)
        writer.add_metadata(self._metadata)
        writer.flush()
        self._queue = QueuedWriter(writer, self._flush_interval_s)
        put = self._queue.put
        on_sample, on_token = raw_handlers(
            put, lambda key: self._asks.put((key, time.monotonic() + JOIN_SETTLE_S)))

        joined_ns = time.time_ns()  # what runs already was alive before anything is recorded
        self._declared = [self._session.declare_subscriber(k, on_sample)
                          for k in (*self.key_exprs, *self.foreign_keys)]
        self._declared += [self._session.liveliness().declare_subscriber(k, on_token) for k in self.key_exprs]
        before = msgspec.json.encode(Liveliness(True, before=True))
        for k in self.key_exprs:  # tokens that were there first: services running before we started
            for reply in self._session.liveliness().get(k, timeout=2.0):
                if reply.ok is not None:
                    put(str(reply.ok.key_expr), before, joined_ns)
                    self._asks.put((str(reply.ok.key_expr), time.monotonic() + JOIN_SETTLE_S))
        self._asker = threading.Thread(target=self._ask_states, name="recorder-states", daemon=True)
        self._asker.start()
        self._declared.append(self._session.liveliness().declare_token(keys.ready("record")))
        self.log("info", "started", output=self.output, keys=self.key_exprs, ros=self.foreign_keys,
                 mode=self.mode, connect=self.connect, listen=self.listen)

    def stop(self) -> None:
        """Undeclare first (no more callbacks), then write what is queued and finish the file."""
        for entity in self._declared:
            entity.undeclare()
        self._declared.clear()
        if self._asker is not None:
            self._asks.put(None)
            self._asker.join(STATE_TIMEOUT_S + 1.0)
            self._asker = None
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._queue is not None:
            self._queue.close(before_finish=self._attach)
            self.log("info", "stopped", output=self.output, messages=self._queue.writer.count,
                     states=self.states)
            self._queue = None

    def _ask_states(self) -> None:
        """Record the state of each service whose token appeared (off Zenoh's callback threads)."""
        import zenoh

        while (item := self._asks.get()) is not None:
            token, not_before = item
            try:
                robot, (_, service) = keys.parse(token)
            except ValueError:
                continue
            if robot == keys.SESSION:
                continue
            state_key = keys.state(robot, service)
            if not any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(state_key)) for k in self.key_exprs):
                continue
            time.sleep(max(0.0, not_before - time.monotonic()))
            answered = False
            for reply in self._session.get(state_key, timeout=STATE_TIMEOUT_S):
                if reply.ok is not None and self._queue is not None:
                    self._queue.put(state_key, reply.ok.payload.to_bytes(), time.time_ns())
                    self.states += 1
                    answered = True
            if not answered:
                self.log("warning", "state_unanswered", key=state_key,
                         note="a replay starts this service afresh")

    def _attach(self, writer: SessionWriter) -> None:
        """The verifier's artifacts, as they are at the end (a verifier may compile after we start)."""
        if self._config is not None:
            names = attach_artifacts(writer, self._config, time.time_ns())
            self.log("info", "attached", artifacts=names)

    def run_until_signal(self) -> int:
        return serve_until_signal(self.start, self.stop, self.log)
