"""The one Zenoh driver of every service: a ``Processor`` becomes a running, observable process.

Subscriptions deliver exactly the processor's inputs (``keys.subscriptions``), so a service receives
only what it consumes; inputs under one stage come through one subscription, whose samples keep the
order they were sent in (the observer needs force and controller state so). The callbacks count the
sample and only enqueue it (they never block Zenoh's threads). One worker thread decodes, calls the
processor, publishes its outputs and answers state queries, so a processor never sees two messages
at once and handles them in arrival order. Slow work a processor hands over (``offload()``, the
verifier's Monte Carlo) runs on a helper thread, its results published by the worker in order, so it
never holds up the next input. Bad messages are logged with key, field and reason, counted, and
dropped: a service never dies of its input. With a state file the processor's snapshot is restored
at start and saved before each batch of outputs is published (and at stop), so a killed service
restarted on it continues from what it last said. The worker sends a heartbeat every ``HEARTBEAT_S``
and follows those of the services its processor watches, so a live process whose worker is stuck
or behind is noticed as well as a dead one."""

from __future__ import annotations

import gc
import json
import os
import queue
import re
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec

from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.identity import Identity, check_tls_endpoints
from radrv.runtime.messages import (
    ENCODING,
    HEARTBEAT_S,
    MAX_PAYLOAD,
    TOPIC_TYPES,
    DependencyChange,
    Heartbeat,
    Message,
    ServiceState,
    decode,
    digest,
    encode,
)
from radrv.runtime.processor import Output, Processor
from radrv.runtime.supervise import live_tokens, serve_until_signal

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# A session silent this long is dead to its peers (Zenoh's default is 10 s): a hung service's
# liveliness token goes after at most this, which bounds how long a hang can go unnoticed. Keep-alives
# (a quarter of it) come from Zenoh's own threads, so a busy Python process still sends them.
LEASE_MS = 1000
LOG_FIRST, LOG_EVERY = 20, 1000  # rejections logged per key: the first ones, then one in so many
# Samples of one key waiting for the worker: beyond this, new ones are dropped and counted (a flood
# on one key costs bounded memory and catch-up time, and never delays the others or the ticks for
# long). 10 s of a 1 kHz sensor: normal traffic never comes near it.
MAX_QUEUED = 10_000
_QUEUE_POLL_S = 0.2  # worker wake-up when idle: bounds the delay of a stop request
# A state query waits for offloaded work in flight (so the snapshot is a point a replay can start
# from), but no longer than this: then it is answered with the work counted as in flight.
QUERY_WAIT_S = 1.0


class Log:
    """Structured logs: one JSON object per line (default stderr), so a log shipper needs no parser."""

    def __init__(self, service: str, robot: str, stream: IO[str] | None = None) -> None:
        self.service = service
        self.robot = robot
        self._stream = stream
        self._lock = threading.Lock()

    def __call__(self, level: str, event: str, **fields: Any) -> None:
        record = {"ts": round(time.time(), 6), "level": level, "service": self.service,
                  "robot": self.robot, "event": event, **fields}
        line = json.dumps(record, default=str)
        with self._lock:
            stream = self._stream or sys.stderr
            stream.write(line + "\n")
            stream.flush()


def zenoh_config(mode: str, connect: Sequence[str] = (), listen: Sequence[str] = (),
                 settings: Mapping[str, Any] | None = None) -> Any:
    """A Zenoh config with explicit endpoints, multicast scouting off (docker drops multicast) and
    the short lease that makes a hang visible; ``settings``: more entries (path: value), e.g. an
    identity's (``radrv.runtime.identity``)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    for path, value in (settings or {}).items():
        conf.insert_json5(path, json.dumps(value))
    return conf


_RUST_PLACE = re.compile(r"\s+at \S+\.rs:\d+\.?")


def zenoh_reason(err: Exception) -> str:
    """Zenoh's error text without the Rust source locations it appends."""
    return _RUST_PLACE.sub("", str(err)).strip()


def open_session(mode: str, connect: Sequence[str], listen: Sequence[str],
                 identity: Identity | None = None) -> Any:
    """A Zenoh session; a failure is one ConnectionError saying what was tried, without Rust places.
    With an ``identity`` it is a TLS client of a secured router: a peer (``listen``) would take
    sessions the router's rules never see."""
    import zenoh

    if identity is not None:
        if listen:
            raise RadrvError(f"{identity.user}: a secured session is a client of the router; listening "
                             f"on {', '.join(listen)} would let peers in outside its rules")
        check_tls_endpoints(connect, identity.user)
    try:
        return zenoh.open(zenoh_config(mode, connect, listen, identity and identity.settings()))
    except zenoh.ZError as err:
        raise ConnectionError(f"cannot open a Zenoh session ({mode}, connect {list(connect)}, "
                              f"listen {list(listen)}): {zenoh_reason(err)}") from err


def session_mode(connect: Sequence[str], listen: Sequence[str]) -> tuple[str, list[str]]:
    """Client of a router by default (clients accept no sessions); ``--listen`` makes a peer that
    others connect to, also connected to the ``connect`` endpoints if any."""
    if listen:
        return "peer", list(connect)
    return "client", list(connect) or [DEFAULT_ENDPOINT]


EXCERPT = 200  # characters of a value from the wire that a log record carries at most


def _sparse(count: int) -> bool:
    """Log the ``count``-th of a kind of failure? The first ones of each key, then one in LOG_EVERY:
    a flood of bad input must not become a flood of log lines."""
    return count <= LOG_FIRST or count % LOG_EVERY == 0


def excerpt(text: str, limit: int = EXCERPT) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was: no log line carries a whole
    hostile value."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


_AT_FIELD = re.compile(r"^(?P<reason>.*?) - at `\$\.?(?P<field>[^`]*)`$")
_MISSING_FIELD = re.compile(r"^Object missing required field `(?P<field>[^`]*)`")


def describe_rejection(err: Exception) -> tuple[str, str]:
    """(field, reason) of a msgspec error; field "" when it concerns the whole payload."""
    text = str(err)
    if m := _AT_FIELD.match(text):
        return m["field"], m["reason"].replace("`", "")
    if m := _MISSING_FIELD.match(text):
        return m["field"], "missing required field"
    return "", text.replace("`", "")


class ScaledClock:
    """Wall time sped up by ``speedup`` around a shared ``epoch_ns``, so processes agree on "now"."""

    def __init__(self, speedup: float = 1.0, epoch_ns: int | None = None) -> None:
        if speedup <= 0:
            raise ValueError("speedup must be positive")
        self.speedup = speedup
        self.epoch_ns = time.time_ns() if epoch_ns is None else epoch_ns

    def __call__(self) -> int:
        return self.epoch_ns + int((time.time_ns() - self.epoch_ns) * self.speedup)


@dataclass
class Counters:
    received: Counter[str] = field(default_factory=Counter)  # per key, in the callback, before any check
    handled: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)  # per key, beyond MAX_QUEUED waiting
    published: Counter[str] = field(default_factory=Counter)
    errors: int = 0
    ticks: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {"received": dict(self.received), "handled": dict(self.handled),
                "rejected": dict(self.rejected), "dropped": dict(self.dropped),
                "published": dict(self.published),
                "errors": self.errors, "ticks": self.ticks}


_STOP = object()


class ServiceRunner:
    """Runs one processor for one robot on a Zenoh session until ``stop()``.

    The worker calls ``processor.tick(clock())`` every ``processor.tick_period_s`` of clock time (a
    sped-up clock ticks more often in wall time); ``None`` means never. ``state_file``: the
    processor's state survives a restart there (its ``restore`` must accept its ``snapshot``).
    ``skew_s``: (ahead, behind) in wall seconds; a message stamped further from ``clock()`` is
    refused (``None``: stamps are not compared, as when a test drives the clock).
    """

    def __init__(
        self,
        processor: Processor,
        robot: str,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        clock: ScaledClock | None = None,
        log: Log | None = None,
        state_file: Path | None = None,
        skew_s: tuple[float, float] | None = None,
        identity: Identity | None = None,
    ) -> None:
        self.processor = processor
        self.robot = keys.check_robot_id(robot)
        self.mode, self.connect = session_mode(connect, listen)
        self.listen = list(listen)
        self.clock = clock or ScaledClock()
        period = processor.tick_period_s
        # a processor's period is in its own (possibly sped-up) time; the worker waits in wall time
        self.tick_period_s = period / self.clock.speedup if period else None
        self.log = log or Log(processor.name, robot)
        self.counters = Counters()
        self.state_file = state_file
        self._skew_s = skew_s
        self.identity = identity  # to authenticate to a secured router (radrv up --secure)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._session: Any = None
        self._worker: threading.Thread | None = None
        self._stopping = threading.Event()
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()  # offloaded work
        self._helper: threading.Thread | None = None
        self._received_lock = threading.Lock()  # each subscription's callback has a thread of its own
        self._waiting: Counter[str] = Counter()  # per key, samples in the queue
        self._failed: Counter[str] = Counter()  # per topic, inputs the logic raised on
        self._dropped_logged = 0
        self._connected = True  # a client's router, as last seen by the health check
        self._restored = False
        self._last_in: dict[str, bytes] = {}  # per key, the last sample taken from the queue
        self._last_out: dict[str, bytes] = {}  # per key, the last sample published
        self._in_flight = 0  # offloaded jobs handed over and not yet back
        self._deferred: list[tuple[float, Any]] = []  # (answer by, query) waiting for them
        self._lag_ms = 0.0  # how long the sample in hand waited in the queue
        self._beats: dict[str, tuple[int, float]] = {}  # watched service -> (heard at, its lag_ms)
        self._down: dict[str, dict[str, str]] = {}  # watched service -> why it is lost, by cause
        if state_file is not None and state_file.exists():
            try:
                processor.restore(json.loads(state_file.read_text()))
                self._restored = True
            except KeyError as err:
                raise RadrvError(f"state file {state_file}: cannot restore the {processor.name}'s state: "
                                 f"no {err}") from err
            except (OSError, ValueError, TypeError) as err:
                raise RadrvError(f"state file {state_file}: cannot restore the {processor.name}'s state: "
                                 f"{err}") from err

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        """Open the session, declare everything, start the worker. Returns at once."""

        # What exists now (config, the verifier's artifact and compiled closures: ~50 000 objects)
        # lives as long as the service: out of the collector's sight, a full collection walks only
        # what the running service allocates (measured 13 ms -> 0 ms in the verifier)
        gc.freeze()
        name = self.processor.name
        for topic in self.processor.inputs:
            if topic not in TOPIC_TYPES:
                raise ValueError(f"{name}: input {topic} is not a topic of the wire contract")
        self._session = open_session(self.mode, self.connect, self.listen, self.identity)
        token = keys.alive(self.robot, name)
        if live_tokens(self._session, token, timeout_s=0.5):
            self._session.close()
            self._session = None
            self.processor.close()
            raise RadrvError(f"the {name} of robot {self.robot} is already running (its liveliness token "
                             f"{token} is alive): not starting a second one")
        # Zenoh runs each subscription's callback on a Python thread of its own: one subscription's
        # samples keep their order, two subscriptions' reach the queue in any order; inputs whose
        # order matters share a stage, and the whole stage is one subscription.
        for key_expr in keys.subscriptions(self.robot, self.processor.inputs):
            self._declared.append(self._session.declare_subscriber(key_expr, self._on_sample))
        for key_expr in self.processor.raw_inputs:
            self._declared.append(self._session.declare_subscriber(key_expr, self._on_raw))
        self._declared.append(self._session.declare_queryable(keys.state(self.robot, name),
                                                              self._on_query))
        liveliness = self._session.liveliness()
        for service in self.processor.watches:  # with history: the tokens alive now come at once
            self._declared.append(liveliness.declare_subscriber(
                keys.alive(self.robot, service), self._on_liveliness(service), history=True))
            if self.processor.stale_after_s is not None:
                self._declared.append(self._session.declare_subscriber(
                    keys.heartbeat(self.robot, service), self._on_heartbeat(service)))
        self._declared.append(liveliness.declare_token(token))
        for foreign in self.processor.tokens(str(self._session.info.zid())):
            self._declared.append(liveliness.declare_token(foreign))
        self._helper = threading.Thread(target=self._run_jobs, name=f"{name}-offload", daemon=True)
        self._helper.start()
        self._worker = threading.Thread(target=self._work, name=f"{name}-worker", daemon=True)
        self._worker.start()
        self.log("info", "started", mode=self.mode, connect=self.connect, listen=self.listen,
                 inputs=["/".join(t) for t in self.processor.inputs], tick_period_s=self.tick_period_s)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Finish the message in hand, undeclare, close the session."""
        if self._stopping.is_set() or self._session is None:
            return
        self._stopping.set()
        self._queue.put(_STOP)
        if self._worker is not None:
            self._worker.join(timeout_s)
        if self._helper is not None:
            self._jobs.put(_STOP)  # the job in hand finishes; later ones are dropped with the worker
            self._helper.join(timeout_s)
        if self.state_file is not None:
            self._save()
        try:
            self.processor.close()
        except Exception as err:
            self.log("error", "close_failed", error=f"{type(err).__name__}: {err}")
        for entity in reversed(self._declared):
            entity.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self._declared.clear()
        self._publishers.clear()
        if self._session is not None:
            self._session.close()
        self.log("info", "stopped", **self.counters.as_dict())

    def run_until_signal(self) -> int:
        """Start, then block until SIGINT or SIGTERM; the CLI's main loop."""
        return serve_until_signal(self.start, self.stop, self.log, self._healthy)

    def _healthy(self) -> bool:
        """The worker lives (else the service stops); a client's router coming and going is logged
        (Zenoh reconnects by itself; meanwhile every watched token is gone, so the logic is safe)."""
        if self._worker is not None and not self._worker.is_alive():
            self.log("error", "worker_died")
            return False
        if self.mode == "client" and self._session is not None:
            connected = bool(list(self._session.info.routers_zid()))
            if connected != self._connected:
                self._connected = connected
                self.log("info" if connected else "error", "router_back" if connected else "router_lost",
                         connect=self.connect)
        return True

    # -- Zenoh threads: enqueue only -------------------------------------------------------------

    def _on_sample(self, sample: Any) -> None:
        self._enqueue("sample", sample, None)

    def _on_raw(self, sample: Any) -> None:
        attachment = sample.attachment
        self._enqueue("raw", sample, None if attachment is None else attachment.to_bytes())

    def _enqueue(self, kind: str, sample: Any, attachment: bytes | None) -> None:
        key_expr = str(sample.key_expr)
        with self._received_lock:
            self.counters.received[key_expr] += 1
            if self._waiting[key_expr] >= MAX_QUEUED:
                self.counters.dropped[key_expr] += 1
                return
            self._waiting[key_expr] += 1
        self._queue.put((kind, key_expr, sample.payload.to_bytes(), time.monotonic_ns(), attachment))

    def _on_query(self, query: Any) -> None:
        self._queue.put(("query", query))

    def _on_heartbeat(self, service: str) -> Any:
        def callback(sample: Any) -> None:
            self._queue.put(("beat", service, str(sample.key_expr), sample.payload.to_bytes(),
                             time.monotonic_ns()))
        return callback

    def _on_liveliness(self, service: str) -> Any:
        import zenoh

        put = zenoh.SampleKind.PUT

        def callback(sample: Any) -> None:
            self._queue.put(("alive", service, sample.kind == put))
        return callback

    # -- the worker ------------------------------------------------------------------------------

    def _work(self) -> None:
        period_ns = int(self.tick_period_s * 1e9) if self.tick_period_s else None
        # restored from a state file, the processor ticks at once (the estimator says where it is)
        first = 0 if self._restored else period_ns or 0
        next_tick = time.monotonic_ns() + first if period_ns else None
        next_beat = time.monotonic_ns()
        anchored = False
        while True:
            wait_s = min(_QUEUE_POLL_S, max(0.0, (next_beat - time.monotonic_ns()) / 1e9))
            if next_tick is not None:
                wait_s = max(0.0, min(wait_s, (next_tick - time.monotonic_ns()) / 1e9))
            try:
                item = self._queue.get(timeout=wait_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None:
                self._dispatch(item)
            elif self._deferred:
                self._answer_deferred()
            if time.monotonic_ns() >= next_beat:
                self._beat()
                next_beat = time.monotonic_ns() + int(HEARTBEAT_S * 1e9)
            if next_tick is None or period_ns is None:
                continue
            now = time.monotonic_ns()
            # inputs first, but a tick is never more than one period late
            if now >= next_tick and (self._queue.empty() or now >= next_tick + period_ns):
                ticked_at = self._tick()
                if not anchored:
                    # the grid starts where the first tick read the clock: a processor stepping on
                    # its own period from that first "now" (the simulated controller) finds its
                    # next step due at every tick instead of one period later
                    next_tick, anchored = ticked_at, True
                # a late worker skips missed ticks but keeps the grid (tick gets "now" anyway)
                behind = time.monotonic_ns() - next_tick
                next_tick += period_ns * max(1, behind // period_ns + 1)

    def _dispatch(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind in ("sample", "raw"):
            with self._received_lock:
                self._waiting[item[1]] -= 1
            self._lag_ms = (time.monotonic_ns() - item[3]) / 1e6
            if kind == "sample":
                self.handle_payload(item[1], item[2])
            else:
                self.handle_raw_payload(item[1], item[2], item[4])
        elif kind == "beat":
            self._heard(*item[1:])
        elif kind == "done":
            self._in_flight -= 1
            self.publish(item[1])
        elif kind == "failed":
            self._in_flight -= 1
            self.counters.errors += 1
            self.log("error", "offload_failed", error=item[1])
        elif kind == "alive":
            self._watched(item[1], "liveliness", not item[2], "liveliness")
        else:
            self._deferred.append((time.monotonic() + QUERY_WAIT_S, item[1]))
        self._answer_deferred()

    def _answer_deferred(self) -> None:
        """Answer the state queries once no offloaded work is in flight (or they waited long enough)."""
        while self._deferred and (self._in_flight == 0 or time.monotonic() >= self._deferred[0][0]):
            self._answer(self._deferred.pop(0)[1])

    # -- offloaded work --------------------------------------------------------------------------

    def _offload(self) -> None:
        """Hand the processor's offloadable work (e.g. the verifier's Monte Carlo) to the helper
        thread, so the worker stays free for inputs; results come back through the worker's queue
        and are published in the order the work was handed over."""
        for job in self.processor.offload():
            self._in_flight += 1
            self._jobs.put(job)

    def _run_jobs(self) -> None:
        while (job := self._jobs.get()) is not _STOP:
            try:
                self._queue.put(("done", job()))
            except Exception as err:  # counted and logged by the worker, like a handler's failure
                self._queue.put(("failed", f"{type(err).__name__}: {err}"))

    def handle_payload(self, key_expr: str, payload: bytes) -> list[Output]:
        """Decode, validate and handle one sample; returns what was published (for tests)."""
        self._last_in[key_expr] = payload
        try:
            robot, topic = keys.parse(key_expr)
            cls = TOPIC_TYPES[topic]
        except (ValueError, KeyError):
            self._reject(key_expr, "/".join(key_expr.split("/")[2:]), "", "not a radrv data key")
            return []
        label = "/".join(topic)
        if len(payload) > MAX_PAYLOAD:  # refused before any decoding
            self._reject(key_expr, label, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
            return []
        try:
            msg = decode(payload, cls)
        except (msgspec.ValidationError, msgspec.DecodeError) as err:
            fld, reason = describe_rejection(err)
            self._reject(key_expr, label, fld, reason)
            return []
        if msg.robot != robot:
            self._reject(key_expr, label, "robot", f"message for robot {msg.robot!r} on {robot!r}'s key")
            return []
        if self._skew_s is not None and (skew := self._skewed(msg.stamp_ns)):
            self._reject(key_expr, label, "stamp_ns", skew)
            return []
        return self._logic(key_expr, label, lambda: self.processor.handle(topic, msg))

    def handle_raw_payload(self, key_expr: str, payload: bytes, attachment: bytes | None) -> list[Output]:
        """Hand one sample of a raw input (a foreign format) to the processor, which may refuse it
        (``ValueError``: counted and logged as a rejection, with its reason); returns what was
        published (for tests)."""
        self._last_in[key_expr] = payload
        if len(payload) > MAX_PAYLOAD:
            self._reject(key_expr, key_expr, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
            return []
        return self._logic(key_expr, key_expr, lambda: self.processor.handle_raw(
            key_expr, payload, attachment, self.clock()), refusals=True)

    def _logic(self, key_expr: str, label: str, call: Callable[[], list[Output]],
               refusals: bool = False) -> list[Output]:
        """Run the processor on one input and publish what it makes; it never kills the service.
        ``refusals``: its ``ValueError`` refuses the input (rejected, with the reason)."""
        try:
            outputs = call()
        except Exception as err:  # a logic bug (or input it refuses) must not kill the service
            if refusals and isinstance(err, ValueError):
                self._reject(key_expr, label, "", str(err))
                return []
            self.counters.errors += 1
            self._failed[label] += 1
            if _sparse(self._failed[label]):
                self.log("error", "handler_failed", key=key_expr,
                         error=excerpt(f"{type(err).__name__}: {err}"), count=self._failed[label])
            return []
        self.counters.handled[label] += 1
        self.publish(outputs)
        self._offload()
        return outputs

    def _skewed(self, stamp_ns: int) -> str:
        """Why a stamp is too far from this service's clock ("" if it is not), in wall seconds (a
        sped-up clock's time runs faster by its speedup)."""
        assert self._skew_s is not None
        ahead, behind = self._skew_s
        offset_s = (stamp_ns - self.clock()) / 1e9 / self.clock.speedup
        if -behind <= offset_s <= ahead:
            return ""
        return f"{offset_s:+.3f} s from this service's clock (accepted: {ahead:g} s ahead, {behind:g} behind)"

    def _reject(self, key_expr: str, label: str, fld: str, reason: str) -> None:
        """Count every rejection; log it sparingly (``_sparse``), with the count so far."""
        self.counters.rejected[label] += 1
        count = self.counters.rejected[label]
        if _sparse(count):
            self.log("warning", "rejected", key=excerpt(key_expr), field=excerpt(fld), reason=excerpt(reason),
                     count=count)

    def _beat(self) -> None:
        """Say this worker is working (and what it dropped since the last time); find the watched
        services that are not."""
        with self._received_lock:  # the callbacks count under it
            dropped = dict(self.counters.dropped)
        if sum(dropped.values()) != self._dropped_logged:
            self._dropped_logged = sum(dropped.values())
            self.log("warning", "dropped", dropped=dropped, max_queued=MAX_QUEUED)
        lag = self._lag_ms if not self._queue.empty() else 0.0
        beat = Heartbeat(robot=self.robot, stamp_ns=self.clock(), service=self.processor.name,
                         handled=sum(self.counters.handled.values()), lag_ms=lag)
        self._publisher(keys.heartbeat(self.robot, self.processor.name)).put(encode(beat))
        bound = self.processor.stale_after_s
        if bound is None:
            return
        now = time.monotonic_ns()
        for service, (heard_at, lag_ms) in self._beats.items():
            silent_s, behind_s = (now - heard_at) / 1e9, lag_ms / 1e3
            stale = silent_s > bound or behind_s > bound
            if stale != ("stale" in self._down.get(service, {})):
                why = f"stale: no heartbeat for {silent_s:.2f} s" if silent_s > bound else \
                    f"stale: {behind_s:.2f} s behind its inputs"
                self._watched(service, "stale", stale, why)

    def _heard(self, service: str, key_expr: str, payload: bytes, arrived_ns: int) -> None:
        try:
            beat = decode(payload, Heartbeat)
        except (msgspec.ValidationError, msgspec.DecodeError) as err:
            self._reject(key_expr, f"{keys.HEARTBEAT}/{service}", *describe_rejection(err))
            return
        if beat.robot != self.robot or beat.service != service:
            self._reject(key_expr, f"{keys.HEARTBEAT}/{service}", "service",
                         f"a heartbeat of {beat.service!r} of robot {beat.robot!r}")
            return
        self._beats[service] = (arrived_ns, beat.lag_ms)

    def _watched(self, service: str, cause: str, down: bool, why: str) -> None:
        """A watched service is lost for ``cause`` (its liveliness, its heartbeat), or no longer: the
        processor hears of a loss, and of a return once no cause is left (and of every token
        that appears while nothing else is wrong: a service seen at start)."""
        causes = self._down.setdefault(service, {})
        was_down = bool(causes)
        if down:
            causes.setdefault(cause, why)
            if not was_down:
                self._dependency(service, False, why)
        else:
            causes.pop(cause, None)
            if not causes and (was_down or cause == "liveliness"):
                self._dependency(service, True, why)

    def _dependency(self, service: str, alive: bool, why: str) -> None:
        """A watched service came or went: say so (in the log and on the wire, so a recording holds
        it), and publish what the processor makes of it."""
        self.log("info" if alive else "warning", "dependency_alive" if alive else "dependency_lost",
                 dependency=service, **({} if alive else {"why": why}))
        now = self.clock()
        change = DependencyChange(robot=self.robot, stamp_ns=now, service=service, alive=alive,
                                  why="" if alive else why)
        self._send(keys.dependency(self.robot, self.processor.name), change)
        try:
            outputs = self.processor.dependency(service, alive, now, change.why)
        except Exception as err:
            self.counters.errors += 1
            self.log("error", "dependency_failed", dependency=service, error=f"{type(err).__name__}: {err}")
            return
        self.publish(outputs)

    def _tick(self) -> int:
        """Tick the processor; returns the monotonic time at which its "now" was read."""
        ticked_at = time.monotonic_ns()
        try:
            outputs = self.processor.tick(self.clock())
        except Exception as err:
            self.counters.errors += 1
            self.log("error", "tick_failed", error=f"{type(err).__name__}: {err}")
            return ticked_at
        self.counters.ticks += 1
        self.publish(outputs)
        self._offload()
        return ticked_at

    def _save(self) -> None:
        """Write the processor's snapshot atomically (a crash mid-write leaves the previous one); a
        failure is logged and counted, the service goes on."""
        assert self.state_file is not None
        tmp = self.state_file.with_suffix(f".{os.getpid()}.tmp")
        try:
            tmp.write_bytes(msgspec.json.encode(self.processor.snapshot()))
            tmp.replace(self.state_file)
        except (OSError, TypeError, ValueError) as err:
            self.counters.errors += 1
            self.log("error", "save_failed", path=str(self.state_file), error=f"{type(err).__name__}: {err}")
            return

    def publish(self, outputs: list[Output]) -> None:
        """Put the processor's outputs, then the foreign samples it made (``raw_outputs``); log its
        notices."""
        raw = self.processor.raw_outputs()
        if (outputs or raw) and self.state_file is not None:
            self._save()  # before the outputs leave: a restart never repeats what was published
        for topic, msg in outputs:
            self._send(keys.key(self.robot, topic), msg)
            self.counters.published["/".join(topic)] += 1
        for sample in raw:
            self._last_out[sample.key] = sample.payload
            self._publisher(sample.key, sample.reliable, raw=True).put(sample.payload,
                                                                        attachment=sample.attachment)
            self.counters.published[sample.key] += 1
        for notice in self.processor.notices():
            self.log("warning", "notice", text=excerpt(notice))

    def _send(self, key_expr: str, msg: Message) -> None:
        """Put one message, remembered as the key's last (which the state answer is after)."""
        payload = self._last_out[key_expr] = encode(msg)
        self._publisher(key_expr).put(payload)

    def _publisher(self, key_expr: str, reliable: bool = True, raw: bool = False) -> Any:
        pub = self._publishers.get(key_expr)
        if pub is None:
            import zenoh

            # BLOCK, not Zenoh's default DROP: a congested link slows the worker down instead of
            # silently losing samples, and the counters stay exact. A foreign best-effort stream (a
            # ROS sensor topic) drops instead, as ROS does; foreign payloads carry no radrv encoding.
            congestion = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
            pub = self._session.declare_publisher(
                key_expr, encoding=zenoh.Encoding.ZENOH_BYTES if raw else zenoh.Encoding(ENCODING),
                congestion_control=congestion,
                reliability=zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT)
            self._publishers[key_expr] = pub
        return pub

    def state(self) -> ServiceState:
        """What the queryable answers: who, counters, the processor's own snapshot, and which
        samples it is the state after."""
        with self._received_lock:  # the callbacks count under it
            counters = self.counters.as_dict()
        return ServiceState(service=self.processor.name, robot=self.robot, counters=counters,
                            snapshot=self.processor.snapshot(),
                            last_input={k: digest(p) for k, p in self._last_in.items()},
                            last_output={k: digest(p) for k, p in self._last_out.items()},
                            in_flight=self._in_flight)

    def _answer(self, query: Any) -> None:
        import zenoh

        try:
            body = msgspec.json.encode(self.state())
            query.reply(query.key_expr, body, encoding=zenoh.Encoding(ENCODING))
        except Exception as err:
            self.counters.errors += 1
            self.log("error", "query_failed", error=f"{type(err).__name__}: {err}")
            query.reply_err(f"{type(err).__name__}: {err}")
        finally:
            query.drop()


def query_state(session: Any, robot: str, service: str, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """Ask a running service for its state (``None`` when nobody answers in time)."""
    for reply in session.get(keys.state(robot, service), timeout=timeout_s):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return None


def decode_sample(sample: Any) -> tuple[str, tuple[str, str], Message] | None:
    """(robot, topic, message) of a data sample, or ``None`` for anything else (tools and tests)."""
    try:
        robot, topic = keys.parse(str(sample.key_expr))
        return robot, topic, decode(sample.payload.to_bytes(), TOPIC_TYPES[topic])
    except (ValueError, KeyError, msgspec.ValidationError, msgspec.DecodeError):
        return None
