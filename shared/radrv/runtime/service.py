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
import hashlib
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
    decoder,
    digest,
    encode,
)
from radrv.runtime.processor import Output, Processor, Topic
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
SWITCH_INTERVAL_S = 0.0005
_BATCH = 32  # inputs the worker takes in a row before it looks at its heartbeat and tick times
# A state query waits for offloaded work in flight (so the snapshot is a point a replay can start
# from), but no longer than this: then it is answered with the work counted as in flight.
QUERY_WAIT_S = 1.0
# How long a runner takes to stop, at most: well within a supervisor's grace (STOP_GRACE_S)
STOP_S = 3.0
# A replica that now owns a robot waits this long for its previous, live owner to release it
RELEASE_WAIT_S = 2.0
# Discovering robots (``--robots '*'``): a robot none of whose announcers is alive and that sent
# nothing for this long is retired (a controller restarting comes back to the same state)
RETIRE_AFTER_S = 10.0
MAX_ROBOTS = 1000  # robots one discovering process serves: a flood of made-up ids costs bounded memory
TEMPLATE = "_template"  # the robot id of the processor a discovering runner reads its service from


class Log:
    """Structured logs: one JSON object per line (default stderr), so a log shipper needs no parser."""

    def __init__(self, service: str, robot: str, stream: IO[str] | None = None) -> None:
        self.service = service
        self.robot = robot
        self._stream = stream
        self._lock = threading.Lock()

    def of(self, robot: str) -> Log:
        """The same log (its stream, its lock), about one robot."""
        log = Log(self.service, robot, self._stream)
        log._lock = self._lock
        return log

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


@dataclass
class Lane:
    """One robot's processor inside a runner, and what the runner keeps of it: the state file it
    survives a restart by, the last samples it took and published (the state answer is after
    them), the watched services it heard of, its offloaded work in flight and the state queries
    waiting for it."""

    processor: Processor
    robot: str
    log: Log
    state_file: Path | None = None
    restored: bool = False
    last_in: dict[str, bytes] = field(default_factory=dict)  # per key, the last sample taken
    last_out: dict[str, bytes] = field(default_factory=dict)  # per key, the last sample published
    in_flight: int = 0  # offloaded jobs handed over and not yet back
    deferred: list[tuple[float, Any]] = field(default_factory=list)  # (answer by, query) waiting for them
    beats: dict[str, tuple[int, float]] = field(default_factory=dict)  # watched -> (heard at, lag_ms)
    down: dict[str, dict[str, str]] = field(default_factory=dict)  # watched -> why lost, by cause
    counters: Counters = field(default_factory=Counters)
    declared: list[Any] = field(default_factory=list)  # its subscriptions, queryable, tokens
    active: bool = False  # served by this process (a replica serves the robots it owns)
    waiting_since: float | None = None  # owned, waiting for the previous owner to release it
    heard_ns: int = 0  # monotonic time of its last input (a discovered robot retires once silent)
    keys: dict[Topic, str] = field(default_factory=dict)  # its output topics' keys, made once

    def restore(self) -> None:
        """Continue from the state file, if there is one."""
        if self.state_file is not None:
            self.restored = restore_file(self.processor, self.state_file)


def restore_file(processor: Processor, path: Path) -> bool:
    """Restore ``processor`` from the snapshot in ``path``, if it exists (``False`` if not); a file
    that does not restore is a one-line ``RadrvError`` naming it."""
    if not path.exists():
        return False
    name = processor.name
    try:
        processor.restore(json.loads(path.read_text()))
    except KeyError as err:
        raise RadrvError(f"state file {path}: cannot restore the {name}'s state: no {err}") from err
    except (OSError, ValueError, TypeError, AttributeError) as err:
        raise RadrvError(f"state file {path}: cannot restore the {name}'s state: {err}") from err
    return True


@dataclass(frozen=True)
class Discovery:
    """Serve every robot that appears (``--robots '*'``), and the ``given`` ones from the start.

    A robot appears when one of its ``announcers``' liveliness tokens does (its controller, or the
    bridge of a ROS 2 robot), or when data for it arrives; ``build`` makes its processor then (its
    state from ``state_dir``, if it has one there). A robot that appeared is retired (state saved,
    processor closed) once no announcer of it is alive and it sent nothing for ``retire_after_s``;
    a given one is served all along (its token is there before its robot starts: ``radrv up``
    starts the robots once every service holds theirs). Without replicas, each input is one
    subscription for every robot (``rad/*/...``), dispatched by robot id."""

    build: Callable[[str], Processor]
    announcers: tuple[str, ...]
    state_dir: Path | None = None
    retire_after_s: float = RETIRE_AFTER_S
    given: tuple[str, ...] = ()


class ServiceRunner:
    """Runs a service's processors, one per robot (a ``Lane`` each), on one Zenoh session until
    ``stop()``: one worker thread, one helper thread for offloaded work, for all of them.

    The worker calls each ``processor.tick(clock())`` every ``tick_period_s`` of clock time (a
    sped-up clock ticks more often in wall time); ``None`` means never. ``state_files``: by robot,
    where each processor's state survives a restart (its ``restore`` must accept its ``snapshot``).
    ``skew_s``: (ahead, behind) in wall seconds; a message stamped further from ``clock()`` is
    refused (``None``: stamps are not compared, as when a test drives the clock).
    """

    def __init__(
        self,
        processors: Processor | Mapping[str, Processor] | Discovery,
        robot: str | None = None,
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        clock: ScaledClock | None = None,
        log: Log | None = None,
        state_file: Path | None = None,
        state_files: Mapping[str, Path] | None = None,
        skew_s: tuple[float, float] | None = None,
        identity: Identity | None = None,
        replica: str | None = None,
    ) -> None:
        """One robot: ``ServiceRunner(processor, robot, state_file=...)``; several: a mapping of
        robot to processor (all of one service), with ``state_files`` by robot; every robot that
        appears: a ``Discovery``. ``replica``: this process is one replica of the service, named so;
        it serves the robots it owns among the live replicas (``owner``), taking each over from the
        state its previous owner handed on."""
        self.discovery = processors if isinstance(processors, Discovery) else None
        # built before any session (the verifier forks its statistics child here), never served
        self._template = self.discovery.build(TEMPLATE) if self.discovery else None
        if isinstance(processors, Discovery):
            if self._template is not None and self._template.raw_inputs:
                raise ValueError(f"the {self._template.name} speaks for given robots: it discovers none")
            processors = {}
        elif isinstance(processors, Processor):
            if robot is None:
                raise ValueError("a single processor needs its robot")
            processors, state_files = {robot: processors}, {robot: state_file} if state_file else {}
        elif not processors:
            raise ValueError("a runner needs at least one robot's processor")
        names = {p.name for p in (self._template, *processors.values()) if p is not None}
        if len(names) != 1:
            raise ValueError(f"one service per runner, not {sorted(names)}")
        self.name = names.pop()
        self.mode, self.connect = session_mode(connect, listen)
        self.listen = list(listen)
        self.clock = clock or ScaledClock()
        self.log = log or Log(self.name, robot or "*")
        self.lanes: dict[str, Lane] = {}
        for r, proc in processors.items():
            lane = Lane(proc, keys.check_robot_id(r), self.log if len(processors) == 1 else self.log.of(r),
                        (state_files or {}).get(r))
            lane.restore()
            self.lanes[r] = lane
        period = (self._template or next(iter(self.lanes.values())).processor).tick_period_s
        # a processor's period is in its own (possibly sped-up) time; the worker waits in wall time
        self.tick_period_s = period / self.clock.speedup if period else None
        self._skew_s = skew_s
        self.identity = identity  # to authenticate to a secured router (radrv up --secure)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._session: Any = None
        self._worker: threading.Thread | None = None
        self._stopping = threading.Event()
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()  # (lane, offloaded work)
        self._helper: threading.Thread | None = None
        self._jobs_dropped = 0  # offloaded jobs not started when the runner stopped
        self._received_lock = threading.Lock()  # each subscription's callback has a thread of its own
        self._waiting: Counter[str] = Counter()  # per key, samples in the queue
        self._failed: Counter[str] = Counter()  # per topic, inputs the logic raised on
        self._dropped_logged = 0
        self._connected = True  # a client's router, as last seen by the health check
        self._lag_ms = 0.0  # how long the sample in hand waited in the queue
        self.replica = replica
        self._members: set[str] = set()  # the live replicas, this one included
        self._handoffs: dict[str, ServiceState] = {}  # per robot, the last state its owner handed on
        self._zid = ""
        self._routes: dict[str, tuple[str, Topic, str, Any]] = {}  # key -> robot, topic, label, decoder
        self._present: dict[str, set[str]] = {}  # discovered robots: their announcers alive
        self._refused: set[str] = set()  # discovered robots not served (a bad id or state file)
        self._laneless = Counters()  # counted with no lane: retired robots', samples of robots not served
        # one subscription per input for every robot, dispatched by robot id (else one per robot)
        self._wildcard = self.discovery is not None and replica is None

    @property
    def counters(self) -> Counters:
        """Every lane's counters added up (a copy: each lane counts its own)."""
        total = Counters()
        with self._received_lock:
            for c in (self._laneless, *(lane.counters for lane in self.lanes.values())):
                _add(total, c)
        return total

    @property
    def processor(self) -> Processor:
        """The processor of a one-robot runner."""
        [lane] = self.lanes.values()
        return lane.processor

    # -- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        """Open the session, declare everything, start the worker. Returns at once."""

        # What exists now (config, the verifier's artifact and compiled closures: ~50 000 objects)
        # lives as long as the service: out of the collector's sight, a full collection walks only
        # what the running service allocates (measured 13 ms -> 0 ms in the verifier)
        gc.freeze()
        # The worker and the subscriptions' threads share the GIL: a thread waiting for it asks the
        # holder to let go after this long (Python's default, 5 ms, adds up to that to a sample's
        # wait whenever the worker is busy)
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        name = self.name
        procs = [lane.processor for lane in self.lanes.values()]
        procs += [self._template] if self._template else []
        for proc in procs:
            for topic in proc.inputs:
                if topic not in TOPIC_TYPES:
                    raise ValueError(f"{name}: input {topic} is not a topic of the wire contract")
        self._session = open_session(self.mode, self.connect, self.listen, self.identity)
        if self.replica is not None:
            self._join()
        else:
            self._refuse_doubles()
        if self.discovery is not None:
            self._discover()
            for robot in self.discovery.given:
                if self._adopt(robot) is None:
                    self.stop()
                    raise RadrvError(f"the {name} cannot serve robot {robot}: see the log")
        self._helper = threading.Thread(target=self._run_jobs, name=f"{name}-offload", daemon=True)
        self._helper.start()
        self._worker = threading.Thread(target=self._work, name=f"{name}-worker", daemon=True)
        self._worker.start()
        inputs = sorted({"/".join(t) for proc in procs for t in proc.inputs})
        self.log("info", "started", mode=self.mode, connect=self.connect, listen=self.listen,
                 robots="*" if self.discovery else sorted(self.lanes), replica=self.replica, inputs=inputs,
                 tick_period_s=self.tick_period_s)

    def _refuse_doubles(self) -> None:
        """Serve every robot, unless one is served already (its token is alive)."""
        name = self.name
        tokens = {keys.alive(r, name): r for r in self.lanes}
        running = live_tokens(self._session, keys.alive("*", name), timeout_s=0.5)
        if self.discovery is None:
            running &= set(tokens)
        else:  # serving every robot, it would serve those too
            tokens = {t: keys.parse_token(t)[0] for t in running}
        if running:
            self._session.close()
            self._session = None
            for lane in self.lanes.values():
                lane.processor.close()
            robots = ", ".join(sorted(tokens[t] for t in running))
            raise RadrvError(f"the {name} of robot {robots} is already running (its liveliness token "
                             f"{', '.join(sorted(running))} is alive): not starting a second one")
        self._zid = str(self._session.info.zid())
        for lane in self.lanes.values():
            self._activate(lane)

    # -- discovery --------------------------------------------------------------------------------

    def _discover(self) -> None:
        """One subscription per input for every robot (unless a replica: it subscribes to the robots
        it owns), and the announcers' tokens (with history: the robots there now come at once)."""
        assert self.discovery is not None and self._template is not None
        session = self._session
        if self._wildcard:
            for key_expr in keys.subscriptions("*", self._template.inputs):
                self._declared.append(session.declare_subscriber(key_expr, self._on_sample(None, "sample")))
        liveliness = session.liveliness()
        for announcer in self.discovery.announcers:
            def on_token(sample: Any, announcer: str = announcer) -> None:
                import zenoh

                try:
                    robot = keys.parse_token(str(sample.key_expr))[0]
                except ValueError:
                    return
                self._queue.put(("robot", None, robot, announcer, sample.kind == zenoh.SampleKind.PUT))

            self._declared.append(liveliness.declare_subscriber(keys.alive("*", announcer), on_token,
                                                                history=True))

    def _announced(self, robot: str, announcer: str, alive: bool) -> None:
        present = self._present.setdefault(robot, set())
        (present.add if alive else present.discard)(announcer)
        if alive and robot not in self.lanes:
            self._adopt(robot)

    def _adopt(self, robot: str) -> Lane | None:
        """Start serving a robot that appeared (``None``: it is refused, and stays so)."""
        assert self.discovery is not None
        if robot in self._refused:
            return None
        try:
            if len(self.lanes) >= MAX_ROBOTS:
                raise RadrvError(f"this process serves {MAX_ROBOTS} robots already")
            keys.check_robot_id(robot)
            state_dir = self.discovery.state_dir
            state_file = state_dir / f"{self.name}-{robot}.json" if state_dir else None
            lane = Lane(self.discovery.build(robot), robot, self.log.of(robot), state_file)
            lane.restore()
        except (RadrvError, ValueError) as err:
            if len(self._refused) < MAX_ROBOTS:  # made-up ids cost bounded memory (and log lines)
                self._refused.add(robot)
            if _sparse(len(self._refused)):
                self.log("error", "robot_refused", robot=excerpt(robot), error=excerpt(str(err)),
                         count=len(self._refused))
            return None
        lane.heard_ns = time.monotonic_ns()
        self.lanes[robot] = lane
        lane.log("info", "robot_adopted", restored=lane.restored)
        if self.replica is None:
            self._activate(lane)
        else:
            self._rebalance()
        if lane.restored and lane.active and self.tick_period_s:
            self._tick(lane)  # as at a restart: says where it is, before any new input
        return lane

    def _retire_silent(self) -> None:
        """Retire the discovered robots that are gone: no announcer alive, nothing heard lately."""
        assert self.discovery is not None
        now, bound, given = time.monotonic_ns(), self.discovery.retire_after_s * 1e9, self.discovery.given
        for robot, lane in list(self.lanes.items()):
            if robot not in given and not self._present.get(robot) and now - lane.heard_ns > bound:
                self._retire(lane)

    def _retire(self, lane: Lane) -> None:
        """Stop serving a robot for good: its state saved (or handed on), its lane closed."""
        if lane.state_file is not None:
            self._save(lane)
        if self.replica is not None and lane.active:
            self._hand_on(lane, released=True)
        if lane.active:
            self._release(lane, log=False)
        self._close(lane)
        with self._received_lock:
            _add(self._laneless, lane.counters)
            del self.lanes[lane.robot]
        self._present.pop(lane.robot, None)
        lane.log("info", "robot_retired", silent_s=round((time.monotonic_ns() - lane.heard_ns) / 1e9, 1))

    # -- replicas ----------------------------------------------------------------------------------

    def _join(self) -> None:
        """Hold this replica's token, learn the others (before serving any robot, so no robot is
        served twice at start), follow them and the state their robots are handed on with."""
        assert self.replica is not None
        name, session = self.name, self._session
        me = keys.replica(name, self.replica)
        if me in live_tokens(session, keys.replica(name, "*"), timeout_s=0.5):
            session.close()
            self._session = None
            raise RadrvError(f"replica {self.replica} of the {name} is already running: not starting it "
                             "twice")
        self._zid = str(session.info.zid())
        liveliness = session.liveliness()
        def on_handoff(sample: Any) -> None:
            self._queue.put(("handoff", None, sample.payload.to_bytes()))

        self._declared.append(session.declare_subscriber(keys.handoff("*", name), on_handoff))
        self._declared.append(liveliness.declare_token(me))
        self._members = {t.rsplit("/", 1)[1] for t in live_tokens(session, keys.replica(name, "*"))}
        self._members.add(self.replica)

        def on_member(sample: Any) -> None:
            import zenoh

            self._queue.put(("member", None, str(sample.key_expr).rsplit("/", 1)[1],
                             sample.kind == zenoh.SampleKind.PUT))

        self._declared.append(liveliness.declare_subscriber(keys.replica(name, "*"), on_member))
        self._rebalance()

    def owner(self, robot: str) -> str:
        """The live replica that serves ``robot``: rendezvous hashing, so every replica reaches the
        same answer from the same members, and a change of members moves only the robots it must."""
        return rendezvous(robot, self._members)

    def _rebalance(self) -> None:
        """Give up the robots this replica no longer owns (handing their state on), take up those it
        now owns: at once when their previous owner is gone, else once it has released them."""
        for lane in self.lanes.values():
            mine = self.owner(lane.robot) == self.replica
            if lane.active and not mine:
                self._hand_on(lane, released=True)
                self._release(lane)
            elif mine and not lane.active:
                if self._holder(lane.robot) in self._members - {self.replica}:
                    lane.waiting_since = lane.waiting_since or time.monotonic()
                else:
                    self._activate(lane)
            elif not mine:
                lane.waiting_since = None

    def _holder(self, robot: str) -> str:
        """Who serves ``robot`` now, as far as this replica knows: the replica that last handed its
        state on (unless it released it), else the one that owned it among the others (this
        replica only now joining or counting itself)."""
        last = self._handoffs.get(robot)
        if last is not None:
            return "" if last.released else last.replica
        others = self._members - {self.replica}
        return rendezvous(robot, others) if others else ""

    def _handoff_heard(self, payload: bytes) -> None:
        try:
            state = msgspec.json.decode(payload, type=ServiceState)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        lane = self.lanes.get(state.robot)
        if lane is None or state.replica == self.replica:
            return
        self._handoffs[state.robot] = state
        if state.released and lane.waiting_since is not None:
            self._activate(lane)

    def _activate(self, lane: Lane) -> None:
        """Serve a robot: from the state its previous owner handed on, if any."""
        lane.waiting_since = None
        last = self._handoffs.pop(lane.robot, None)
        if last is not None:
            try:
                lane.processor.restore(last.snapshot)
            except (KeyError, ValueError, TypeError) as err:
                lane.log("warning", "handoff_not_restored", replica=last.replica, error=excerpt(str(err)))
            else:
                lane.log("info", "taken_over", previous=last.replica, released=last.released)
        self._declare(lane, self._zid)
        lane.active = True

    def _release(self, lane: Lane, log: bool = True) -> None:
        """Stop serving a robot here (another replica owns it now)."""
        for entity in reversed(lane.declared):
            entity.undeclare()
        lane.declared.clear()
        lane.active = False
        if log:
            lane.log("info", "given_up", owner=self.owner(lane.robot))

    def _hand_on(self, lane: Lane, released: bool = False) -> None:
        """Put the robot's state where the replica that takes it over finds it."""
        state = msgspec.structs.replace(self.state(lane.robot), released=released)
        self._publisher(keys.handoff(lane.robot, self.name)).put(msgspec.json.encode(state))

    def _check_waiting(self) -> None:
        """A previous owner that does not release a robot in time (stuck) loses it anyway."""
        for lane in self.lanes.values():
            if lane.waiting_since is not None and time.monotonic() - lane.waiting_since > RELEASE_WAIT_S:
                lane.log("warning", "not_released", waited_s=RELEASE_WAIT_S)
                self._activate(lane)

    def active_lanes(self) -> list[Lane]:
        return [lane for lane in self.lanes.values() if lane.active]

    def _declare(self, lane: Lane, zid: str) -> None:
        """A lane's subscriptions (exactly its inputs), queryable, watches and tokens.

        Zenoh runs each subscription's callback on a Python thread of its own: one subscription's
        samples keep their order, two subscriptions' reach the queue in any order; inputs whose
        order matters share a stage, and the whole stage is one subscription."""
        session, proc, robot = self._session, lane.processor, lane.robot
        for key_expr in [] if self._wildcard else keys.subscriptions(robot, proc.inputs):
            lane.declared.append(session.declare_subscriber(key_expr, self._on_sample(lane, "sample")))
        for key_expr in proc.raw_inputs:
            lane.declared.append(session.declare_subscriber(key_expr, self._on_sample(lane, "raw")))
        def on_query(query: Any) -> None:
            self._queue.put(("query", lane, query))

        lane.declared.append(session.declare_queryable(keys.state(robot, proc.name), on_query))
        liveliness = session.liveliness()
        for service in proc.watches:  # with history: the tokens alive now come at once
            lane.declared.append(liveliness.declare_subscriber(
                keys.alive(robot, service), self._on_liveliness(lane, service), history=True))
            if proc.stale_after_s is not None:
                lane.declared.append(session.declare_subscriber(
                    keys.heartbeat(robot, service), self._on_heartbeat(lane, service)))
        lane.declared.append(liveliness.declare_token(keys.alive(robot, proc.name)))
        for foreign in proc.tokens(zid):
            lane.declared.append(liveliness.declare_token(foreign))

    def stop(self, timeout_s: float = STOP_S) -> None:
        """Finish the message in hand, undeclare, close the session, all within about ``timeout_s``
        (less than a supervisor's grace). Offloaded work not yet started is dropped, as its results
        would be (the worker that publishes them is gone); the processors are closed before the job
        in hand is waited for, so a job waiting on what one holds (the verifier's statistics child,
        starved on a busy machine) ends then."""
        if self._stopping.is_set() or self._session is None:
            return
        deadline = time.monotonic() + timeout_s
        self._stopping.set()
        self._queue.put(_STOP)
        if self._worker is not None:
            self._worker.join(max(0.0, deadline - time.monotonic()))
        self._jobs.put(_STOP)
        for lane in self.lanes.values():
            self._close(lane)
        if self._template is not None:
            self._template.close()
        if self._helper is not None:
            self._helper.join(max(0.0, deadline - time.monotonic()))
        for lane in self.lanes.values():
            if lane.state_file is not None:
                self._save(lane)
            if self.replica is not None and lane.active:
                self._hand_on(lane, released=True)  # a stopping replica's robots go on at once
        for lane in self.lanes.values():
            for entity in reversed(lane.declared):
                entity.undeclare()
        for entity in reversed(self._declared):
            entity.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()
        self._declared.clear()
        self._publishers.clear()
        if self._session is not None:
            self._session.close()
        self.log("info", "stopped", offload_dropped=self._jobs_dropped, **self.counters.as_dict())

    def _close(self, lane: Lane) -> None:
        try:
            lane.processor.close()
        except Exception as err:
            lane.log("error", "close_failed", error=f"{type(err).__name__}: {err}")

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

    def _on_sample(self, lane: Lane | None, kind: str) -> Callable[[Any], None]:
        """``lane`` ``None``: every robot's samples, each to its robot's lane (the worker makes one
        for a robot it has none for, and counts its sample received)."""
        lanes = self.lanes

        def callback(sample: Any) -> None:
            key_expr = str(sample.key_expr)
            attachment = sample.attachment if kind == "raw" else None
            to = lane or lanes.get(key_expr.split("/", 2)[1])
            with self._received_lock:
                if to is not None:
                    to.counters.received[key_expr] += 1
                if self._waiting[key_expr] >= MAX_QUEUED:
                    (to.counters if to is not None else self._laneless).dropped[key_expr] += 1
                    return
                self._waiting[key_expr] += 1
            self._queue.put((kind, to, key_expr, sample.payload.to_bytes(), time.monotonic_ns(),
                             None if attachment is None else attachment.to_bytes()))
        return callback

    def _on_heartbeat(self, lane: Lane, service: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            self._queue.put(("beat", lane, service, str(sample.key_expr), sample.payload.to_bytes(),
                             time.monotonic_ns()))
        return callback

    def _on_liveliness(self, lane: Lane, service: str) -> Callable[[Any], None]:
        import zenoh

        put = zenoh.SampleKind.PUT

        def callback(sample: Any) -> None:
            self._queue.put(("alive", lane, service, sample.kind == put))
        return callback

    # -- the worker ------------------------------------------------------------------------------

    def _work(self) -> None:
        period_ns = int(self.tick_period_s * 1e9) if self.tick_period_s else None
        # restored from a state file, the processor ticks at once (the estimator says where it is)
        restored = any(lane.restored for lane in self.lanes.values())
        first = 0 if restored else period_ns or 0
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
                for _ in range(_BATCH - 1):  # what else waits, before the clock is looked at again
                    try:
                        item = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        return
                    self._dispatch(item)
            else:
                for lane in self.active_lanes():
                    self._answer_deferred(lane)
            if time.monotonic_ns() >= next_beat:
                self._log_dropped()
                if self.replica is not None:
                    self._check_waiting()
                if self.discovery is not None:
                    self._retire_silent()
                for lane in self.active_lanes():
                    self._beat(lane)
                next_beat = time.monotonic_ns() + int(HEARTBEAT_S * 1e9)
            if next_tick is None or period_ns is None:
                continue
            now = time.monotonic_ns()
            # inputs first, but a tick is never more than one period late
            if now >= next_tick and (self._queue.empty() or now >= next_tick + period_ns):
                ticked_at = min((self._tick(lane) for lane in self.active_lanes()),
                                default=time.monotonic_ns())
                if not anchored:
                    # the grid starts where the first tick read the clock: a processor stepping on
                    # its own period from that first "now" (the simulated controller) finds its
                    # next step due at every tick instead of one period later
                    next_tick, anchored = ticked_at, True
                # a late worker skips missed ticks but keeps the grid (tick gets "now" anyway)
                behind = time.monotonic_ns() - next_tick
                next_tick += period_ns * max(1, behind // period_ns + 1)

    def _dispatch(self, item: tuple[Any, ...]) -> None:
        kind, lane = item[0], item[1]
        if kind == "member":
            (self._members.add if item[3] else self._members.discard)(item[2])
            self._members.add(self.replica or "")
            self._rebalance()
            return
        if kind == "handoff":
            self._handoff_heard(item[2])
            return
        if kind == "robot":
            self._announced(*item[2:])
            return
        sample = kind in ("sample", "raw")
        if sample:
            with self._received_lock:
                self._waiting[item[2]] -= 1
        if lane is None:  # a sample of a robot without a lane when it arrived
            robot = item[2].split("/", 2)[1]
            lane = self.lanes.get(robot) or self._adopt(robot)
            if lane is None:  # refused (a bad id, a bad state file, too many robots): counted
                with self._received_lock:
                    self._laneless.received[item[2]] += 1
                    self._laneless.rejected["/".join(item[2].split("/")[2:])] += 1
                return
            with self._received_lock:
                lane.counters.received[item[2]] += 1
        if not lane.active:
            return  # given up since this was queued: its new owner has it
        if sample:
            self._lag_ms = (time.monotonic_ns() - item[4]) / 1e6
            lane.heard_ns = item[4]
            if kind == "sample":
                self._handle(lane, item[2], item[3])
            else:
                self._handle_raw(lane, item[2], item[3], item[5])
        elif kind == "beat":
            self._heard(lane, *item[2:])
        elif kind == "done":
            lane.in_flight -= 1
            self.publish(lane, item[2])
        elif kind == "failed":
            lane.in_flight -= 1
            lane.counters.errors += 1
            lane.log("error", "offload_failed", error=item[2])
        elif kind == "alive":
            self._watched(lane, item[2], "liveliness", not item[3], "liveliness")
        else:
            lane.deferred.append((time.monotonic() + QUERY_WAIT_S, item[2]))
        self._answer_deferred(lane)

    def _answer_deferred(self, lane: Lane) -> None:
        """Answer the state queries once no offloaded work is in flight (or they waited long enough)."""
        while lane.deferred and (lane.in_flight == 0 or time.monotonic() >= lane.deferred[0][0]):
            self._answer(lane, lane.deferred.pop(0)[1])

    # -- offloaded work --------------------------------------------------------------------------

    def _offload(self, lane: Lane) -> None:
        """Hand the processor's offloadable work (e.g. the verifier's Monte Carlo) to the helper
        thread, so the worker stays free for inputs; results come back through the worker's queue
        and are published in the order the work was handed over."""
        for job in lane.processor.offload():
            lane.in_flight += 1
            self._jobs.put((lane, job))

    def _run_jobs(self) -> None:
        while (item := self._jobs.get()) is not _STOP:
            if self._stopping.is_set():  # nobody would publish its result
                self._jobs_dropped += 1
                continue
            lane, job = item
            try:
                self._queue.put(("done", lane, job()))
            except Exception as err:  # counted and logged by the worker, like a handler's failure
                self._queue.put(("failed", lane, f"{type(err).__name__}: {err}"))

    def handle_payload(self, key_expr: str, payload: bytes) -> list[Output]:
        """Decode, validate and handle one sample of the robot its key names; returns what was
        published (for tests)."""
        try:
            robot = keys.parse(key_expr)[0]
        except ValueError:
            robot = ""
        lane = self.lanes.get(robot) or next(iter(self.lanes.values()))
        return self._handle(lane, key_expr, payload)

    def _handle(self, lane: Lane, key_expr: str, payload: bytes) -> list[Output]:
        lane.last_in[key_expr] = payload
        route = self._routes.get(key_expr)
        if route is None:
            try:
                robot, topic = keys.parse(key_expr)
                route = (robot, topic, "/".join(topic), decoder(TOPIC_TYPES[topic]))
            except (ValueError, KeyError):
                self._reject(lane, key_expr, "/".join(key_expr.split("/")[2:]), "", "not a radrv data key")
                return []
            if robot in self.lanes and len(self._routes) < MAX_ROBOTS * len(TOPIC_TYPES):
                self._routes[key_expr] = route
        robot, topic, label, typed = route
        if len(payload) > MAX_PAYLOAD:  # refused before any decoding
            self._reject(lane, key_expr, label, "", f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
            return []
        try:
            msg = typed.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError) as err:
            fld, reason = describe_rejection(err)
            self._reject(lane, key_expr, label, fld, reason)
            return []
        if msg.robot != robot or robot != lane.robot:
            self._reject(lane, key_expr, label, "robot",
                         f"message for robot {msg.robot!r} on {robot!r}'s key")
            return []
        if self._skew_s is not None and (skew := self._skewed(msg.stamp_ns)):
            self._reject(lane, key_expr, label, "stamp_ns", skew)
            return []
        return self._logic(lane, key_expr, label, lambda: lane.processor.handle(topic, msg))

    def _handle_raw(self, lane: Lane, key_expr: str, payload: bytes,
                    attachment: bytes | None) -> list[Output]:
        """A ``ValueError`` of the processor refuses the sample: counted and logged as a rejection,
        with its reason."""
        lane.last_in[key_expr] = payload
        if len(payload) > MAX_PAYLOAD:
            self._reject(lane, key_expr, key_expr, "",
                         f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
            return []
        return self._logic(lane, key_expr, key_expr, lambda: lane.processor.handle_raw(
            key_expr, payload, attachment, self.clock()), refusals=True)

    def _logic(self, lane: Lane, key_expr: str, label: str, call: Callable[[], list[Output]],
               refusals: bool = False) -> list[Output]:
        """Run the processor on one input and publish what it makes; it never kills the service.
        ``refusals``: its ``ValueError`` refuses the input (rejected, with the reason)."""
        try:
            outputs = call()
        except Exception as err:  # a logic bug (or input it refuses) must not kill the service
            if refusals and isinstance(err, ValueError):
                self._reject(lane, key_expr, label, "", str(err))
                return []
            lane.counters.errors += 1
            self._failed[label] += 1
            if _sparse(self._failed[label]):
                lane.log("error", "handler_failed", key=key_expr,
                         error=excerpt(f"{type(err).__name__}: {err}"), count=self._failed[label])
            return []
        lane.counters.handled[label] += 1
        self.publish(lane, outputs)
        self._offload(lane)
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

    def _reject(self, lane: Lane, key_expr: str, label: str, fld: str, reason: str) -> None:
        """Count every rejection; log it sparingly (``_sparse``), with the count so far."""
        lane.counters.rejected[label] += 1
        count = lane.counters.rejected[label]
        if _sparse(count):
            lane.log("warning", "rejected", key=excerpt(key_expr), field=excerpt(fld), reason=excerpt(reason),
                     count=count)

    def _log_dropped(self) -> None:
        """Say what the callbacks dropped since the last time (a flood on a key)."""
        dropped = dict(self.counters.dropped)
        if sum(dropped.values()) != self._dropped_logged:
            self._dropped_logged = sum(dropped.values())
            self.log("warning", "dropped", dropped=dropped, max_queued=MAX_QUEUED)

    def _beat(self, lane: Lane) -> None:
        """Say this lane's worker is working; find the watched services that are not."""
        lag = self._lag_ms if not self._queue.empty() else 0.0
        proc = lane.processor
        beat = Heartbeat(robot=lane.robot, stamp_ns=self.clock(), service=proc.name,
                         handled=sum(lane.counters.handled.values()), lag_ms=lag)
        self._publisher(keys.heartbeat(lane.robot, proc.name)).put(encode(beat))
        bound = proc.stale_after_s
        if bound is None:
            return
        now = time.monotonic_ns()
        for service, (heard_at, lag_ms) in lane.beats.items():
            silent_s, behind_s = (now - heard_at) / 1e9, lag_ms / 1e3
            stale = silent_s > bound or behind_s > bound
            if stale != ("stale" in lane.down.get(service, {})):
                why = f"stale: no heartbeat for {silent_s:.2f} s" if silent_s > bound else \
                    f"stale: {behind_s:.2f} s behind its inputs"
                self._watched(lane, service, "stale", stale, why)

    def _heard(self, lane: Lane, service: str, key_expr: str, payload: bytes, arrived_ns: int) -> None:
        try:
            beat = decode(payload, Heartbeat)
        except (msgspec.ValidationError, msgspec.DecodeError) as err:
            self._reject(lane, key_expr, f"{keys.HEARTBEAT}/{service}", *describe_rejection(err))
            return
        if beat.robot != lane.robot or beat.service != service:
            self._reject(lane, key_expr, f"{keys.HEARTBEAT}/{service}", "service",
                         f"a heartbeat of {beat.service!r} of robot {beat.robot!r}")
            return
        lane.beats[service] = (arrived_ns, beat.lag_ms)

    def _watched(self, lane: Lane, service: str, cause: str, down: bool, why: str) -> None:
        """A watched service is lost for ``cause`` (its liveliness, its heartbeat), or no longer: the
        processor hears of a loss, and of a return once no cause is left (and of every token
        that appears while nothing else is wrong: a service seen at start)."""
        causes = lane.down.setdefault(service, {})
        was_down = bool(causes)
        if down:
            causes.setdefault(cause, why)
            if not was_down:
                self._dependency(lane, service, False, why)
        else:
            causes.pop(cause, None)
            if not causes and (was_down or cause == "liveliness"):
                self._dependency(lane, service, True, why)

    def _dependency(self, lane: Lane, service: str, alive: bool, why: str) -> None:
        """A watched service came or went: say so (in the log and on the wire, so a recording holds
        it), and publish what the processor makes of it."""
        lane.log("info" if alive else "warning", "dependency_alive" if alive else "dependency_lost",
                 dependency=service, **({} if alive else {"why": why}))
        now = self.clock()
        change = DependencyChange(robot=lane.robot, stamp_ns=now, service=service, alive=alive,
                                  why="" if alive else why)
        self._send(lane, keys.dependency(lane.robot, lane.processor.name), change)
        try:
            outputs = lane.processor.dependency(service, alive, now, change.why)
        except Exception as err:
            lane.counters.errors += 1
            lane.log("error", "dependency_failed", dependency=service, error=f"{type(err).__name__}: {err}")
            return
        self.publish(lane, outputs)

    def _tick(self, lane: Lane) -> int:
        """Tick the processor; returns the monotonic time at which its "now" was read."""
        ticked_at = time.monotonic_ns()
        try:
            outputs = lane.processor.tick(self.clock())
        except Exception as err:
            lane.counters.errors += 1
            lane.log("error", "tick_failed", error=f"{type(err).__name__}: {err}")
            return ticked_at
        lane.counters.ticks += 1
        self.publish(lane, outputs)
        self._offload(lane)
        return ticked_at

    def _save(self, lane: Lane) -> None:
        """Write the processor's snapshot atomically (a crash mid-write leaves the previous one); a
        failure is logged and counted, the service goes on."""
        assert lane.state_file is not None
        tmp = lane.state_file.with_suffix(f".{os.getpid()}.tmp")
        try:
            tmp.write_bytes(msgspec.json.encode(lane.processor.snapshot()))
            tmp.replace(lane.state_file)
        except (OSError, TypeError, ValueError) as err:
            lane.counters.errors += 1
            lane.log("error", "save_failed", path=str(lane.state_file), error=f"{type(err).__name__}: {err}")
            return

    def publish(self, lane: Lane, outputs: list[Output]) -> None:
        """Put the processor's outputs, then the foreign samples it made (``raw_outputs``); log its
        notices."""
        proc = lane.processor
        raw = proc.raw_outputs()
        if (outputs or raw) and lane.state_file is not None:
            self._save(lane)  # before the outputs leave: a restart never repeats what was published
        for topic, msg in outputs:
            key_expr = lane.keys.get(topic) or lane.keys.setdefault(topic, keys.key(lane.robot, topic))
            self._send(lane, key_expr, msg)
            lane.counters.published["/".join(topic)] += 1
        for sample in raw:
            lane.last_out[sample.key] = sample.payload
            self._publisher(sample.key, sample.reliable, raw=True).put(sample.payload,
                                                                        attachment=sample.attachment)
            lane.counters.published[sample.key] += 1
        for notice in proc.notices():
            lane.log("warning", "notice", text=excerpt(notice))
        if self.replica is not None and outputs:
            self._hand_on(lane)

    def _send(self, lane: Lane, key_expr: str, msg: Message) -> None:
        """Put one message, remembered as the key's last (which the state answer is after)."""
        payload = lane.last_out[key_expr] = encode(msg)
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

    def state(self, robot: str | None = None) -> ServiceState:
        """What the queryable answers for a robot (the only one by default): who, counters, the
        processor's own snapshot, and which samples it is the state after."""
        lane = self.lanes[robot] if robot is not None else next(iter(self.lanes.values()))
        with self._received_lock:  # the callbacks count under it
            counters = lane.counters.as_dict()
        return ServiceState(service=lane.processor.name, robot=lane.robot, counters=counters,
                            snapshot=lane.processor.snapshot(),
                            last_input={k: digest(p) for k, p in lane.last_in.items()},
                            last_output={k: digest(p) for k, p in lane.last_out.items()},
                            in_flight=lane.in_flight, replica=self.replica or "")

    def _answer(self, lane: Lane, query: Any) -> None:
        import zenoh

        try:
            body = msgspec.json.encode(self.state(lane.robot))
            query.reply(keys.state(lane.robot, self.name), body, encoding=zenoh.Encoding(ENCODING))
        except Exception as err:
            lane.counters.errors += 1
            lane.log("error", "query_failed", error=f"{type(err).__name__}: {err}")
            query.reply_err(f"{type(err).__name__}: {err}")
        finally:
            query.drop()


def _add(total: Counters, counters: Counters) -> None:
    for name in ("received", "handled", "rejected", "dropped", "published"):
        getattr(total, name).update(getattr(counters, name))
    total.errors += counters.errors
    total.ticks += counters.ticks


def rendezvous(robot: str, members: set[str]) -> str:
    """The member with the highest hash of robot and member (highest random weight)."""
    return max(members, key=lambda m: hashlib.sha256(f"{robot}/{m}".encode()).digest())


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
