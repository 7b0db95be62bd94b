"""``replay --check``: run the services' logic on a recording's inputs and compare with its outputs.

The recording's log-time order is taken as the order in which each service received its messages
(one router forwards everything, so the recorder and the services see the same order), with one
allowance: an output the logic cannot have made yet (nothing published, every input so far handed
over) may have overtaken its cause on the way to the recorder, which hears the input and the
service's answer over different paths; it waits for the inputs recorded up to ``EARLY_S`` after it
(in log time) before it counts as a difference. Inputs
(sensor, chat, controller state) are queued for the processors that subscribe to them; each recorded
output (observations, estimates, verdicts, commands) is then *pulled* from its producer: the queued
inputs are handed over one at a time until it publishes on that key, and what it publishes must be
the recorded message, field for field and bit for bit. The reproduced message is what downstream
processors then receive, so the whole chain is driven by the inputs alone.

Live services also call ``tick(now)`` on a clock the recording does not hold. For a processor that
ticks (it has ``tick_period_s``) two histories are tried on copies, with ``now`` = the stamp of the
recorded output being pulled: a tick that publishes it, and a silent tick just before the next input
(a tick that moved the processor's clock, which then shows in the output's stamp). A copy whose
output is exactly the recorded message becomes the processor. Work a processor offloads (its
``offload()``, run by the live runner off the input path) publishes in hand-over order but at any
point between immediate outputs, and is matched so. With the services' liveliness in the recording,
a service only hears what was recorded while it was alive; with the state the recorder asked a
service for when it appeared (``radrv.record.joined``), that life of the service starts from the
recorded snapshot, and the recorded messages the snapshot already holds are not handed over again.
What a watching service's runner told it of the services it watches (a ``DependencyChange``, with
the time and the reason) is handed to its ``dependency()`` hook in recorded order, with its inputs.

The file is read straight through with radrv's own parser (``Recording.scan``) while its order is
log-time order, and read ahead by up to ``LOOKAHEAD_S``: what is read is shown to processors that
prefetch (the verifier begins its statistics in its child), which changes nothing they publish.

The processors come from a ``Composer`` the caller hands over (the services' ``pipeline`` module):
this library re-runs the services' logic without knowing the services.
"""

from __future__ import annotations

import copy
import math
import types
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import msgspec

from radrv.record.joined import Life, Start, recorded_starts
from radrv.record.metadata import override_file, recorded_config
from radrv.record.reader import OutOfOrder, Recording, sorted_file_order
from radrv.record.scan import Item
from radrv.record.writer import LIVELINESS_STAGE, Liveliness
from radrv.runtime import keys
from radrv.runtime.config import Config
from radrv.runtime.messages import TOPIC_TYPES, DependencyChange, Message, decode, decoder
from radrv.runtime.processor import Job, Output, Processor, Topic
from radrv.runtime.service import excerpt

INPUT_TOPICS: tuple[Topic, ...] = (keys.WRENCH, keys.TRAJECTORY, keys.UTTERANCE, keys.CONTROLLER_STATE)
# How long before the input that caused it an output may be recorded (observed: microseconds on a
# loaded machine; a tenth of a second is far beyond any that happened, far below a service's period).
EARLY_S = 0.1
# How far the check reads ahead of the message it is at, showing what it reads to the processors
# that prefetch (the verifier begins its Monte Carlo work in its child, on the other core): a few
# estimates' worth, in log time and at most this many messages.
LOOKAHEAD_S = 120.0
LOOKAHEAD_MESSAGES = 16384


class _Route:
    """What the check does with one recorded key, worked out the first time it is seen."""

    __slots__ = ("cls", "decode", "key", "kind", "prefetched", "robot", "subscribers", "topic")

    def __init__(self, key: str, robot: str, topic: Topic, kind: str, cls: type | None,
                 subscribers: tuple[str, ...], prefetched: bool) -> None:
        self.key = key  # under its current name
        self.robot = robot
        self.topic = topic
        self.kind = kind  # "input", "output", "liveliness", "dependency", or "ignored"
        self.cls = cls  # the message type (input and output)
        self.decode = decoder(cls).decode if cls is not None else None  # its typed decoder's
        self.subscribers = subscribers  # the services that take it as an input
        self.prefetched = prefetched  # some service prefetches it


_IGNORED = _Route("", "", ("", ""), "ignored", None, (), False)  # not a key the pipeline knows


@dataclass
class _Pending:
    """A recorded output still to be pulled from its producer (at once, or once its input came)."""

    index: int
    log_time_ns: int
    route: _Route
    msg: Message
    producer: _Service


class Composer(Protocol):
    """Builds the services' processors as the live services run them."""

    names: tuple[str, ...]  # the services re-run, in data-flow order; each publishes under its own stage

    def processor(self, name: str, robot: str) -> Processor: ...


# A recording's configuration, artifacts (by role) and topics -> the composer of its services
Compose = Callable[[Config, Mapping[str, Path], frozenset[Topic]], Composer]


@dataclass
class Difference:
    """The first place where the logic and the recording disagree."""

    index: int  # position of the recorded message in log-time order
    log_offset_s: float  # its log time from the start of the recording
    key: str
    recorded: Message
    reproduced: Message | None  # None: the logic did not publish the recorded message
    fields: list[tuple[str, Any, Any]] = field(default_factory=list)  # (path, recorded, reproduced)

    def describe(self) -> str:
        where = f"message #{self.index} at +{self.log_offset_s:.6f} s on {self.key}"
        if self.reproduced is None:
            return (f"first difference: {where}: the recording has\n  {_json(self.recorded)}\n"
                    f"but the logic published nothing there (with every input up to this point handed over)")
        lines = [f"first difference: {where}:"]
        for path, rec, rep in self.fields:
            lines.append(f"  {path or '(message)'}: recorded {_json(rec)}, reproduced {_json(rep)}")
        return "\n".join(lines)


@dataclass
class Outcome:
    compared: int = 0  # recorded outputs matched against the logic's
    inputs: int = 0  # recorded inputs handed to the logic
    rejected: int = 0  # recorded inputs a service would reject (undecodable, wrong robot)
    ignored: int = 0  # messages on keys outside the pipeline
    ticks: int = 0  # recorded outputs explained by a tick
    trailing: int = 0  # outputs the logic makes from the last inputs, after the recording stops
    joined: list[str] = field(default_factory=list)  # running when the recording began, state unknown
    unrestored: list[str] = field(default_factory=list)  # a recorded state that would not restore, and why
    restored: list[str] = field(default_factory=list)  # lives started from a recorded state
    carried: int = 0  # recorded outputs a restored service had made before its state was taken
    dependencies: int = 0  # watched services' losses and returns handed to the watchers
    difference: Difference | None = None


def _first_on(outputs: list[Output], topic: Topic) -> Message | None:
    return next((m for t, m in outputs if t == topic), None)


def _shareable(value: Any) -> bool:
    """Attributes a probe's copy may share: frozen values, compiled evaluators (pure functions of a
    point, and by far the largest part of a verifier: copying them would cost milliseconds) and
    callable backends such as a confidence worker process (functions of their arguments). Decided
    by the value's type, once per type."""
    cls = type(value)
    known = _SHAREABLE.get(cls)
    if known is None:
        known = _SHAREABLE[cls] = _shareable_type(cls)
    return known


def _shareable_type(cls: type) -> bool:
    if callable(getattr(cls, "evaluate", None)) and callable(getattr(cls, "gradient", None)):
        return True
    if cls is not types.MethodType and any("__call__" in vars(k) for k in cls.__mro__):  # callable
        return True
    params = getattr(cls, "__dataclass_params__", None)
    config = getattr(cls, "__struct_config__", None)
    return bool((params is not None and params.frozen) or (config is not None and config.frozen))


_SHAREABLE: dict[type, bool] = {}


def _copy(proc: Processor) -> Processor:
    """A copy to try a history on: mutable state copied deeply, shareable attributes shared (a
    processor with a ``__deepcopy__`` of its own knows which they are)."""
    if hasattr(type(proc), "__deepcopy__"):
        return copy.deepcopy(proc)
    attrs = vars(proc) if hasattr(proc, "__dict__") else {}
    return copy.deepcopy(proc, {id(v): v for v in attrs.values() if _shareable(v)})


class _Service:
    """One processor of one robot: its undelivered inputs, offloaded work, and unmatched outputs."""

    def __init__(self, proc: Processor, start: Start | None = None) -> None:
        self.proc = proc
        self.alive = True  # receives inputs (False until its liveliness token, when those are recorded)
        self.was_alive = False
        # per key, the index of the last recorded input the processor's state holds, of the last
        # output it had published: the recorded messages up to those are behind it
        self.handled: Mapping[str, int] = start.handled if start else {}
        self.published: Mapping[str, int] = start.published if start else {}
        self.ticks = proc.tick_period_s is not None
        self.queued: deque[tuple[Topic, Message]] = deque()
        self.pending: dict[Topic, deque[Message]] = {}  # published at once by handle or tick
        self.jobs: deque[Job] = deque()  # offloaded work, in hand-over order
        self.done: dict[Topic, deque[Message]] = {}  # what jobs run so far published

    def hand(self, topic: Topic, msg: Message, proc: Processor | None = None) -> list[Output]:
        """One queued item to the processor (or a copy of it): an input, or what the live runner
        told it of a watched service (its recorded ``DependencyChange``)."""
        proc = proc or self.proc
        if isinstance(msg, DependencyChange):
            return self._call(lambda: proc.dependency(msg.service, msg.alive, msg.stamp_ns, msg.why))
        return self._call(lambda: proc.handle(topic, msg))

    @staticmethod
    def _call(work: Callable[[], list[Output]]) -> list[Output]:
        """Run logic as the live runner does: an exception is logged there and publishes nothing."""
        try:
            return work()
        except Exception:
            return []

    def _take(self, outputs: list[Output]) -> None:
        """What the processor published, then (like the runner) the work it offloads, if any."""
        for topic, msg in outputs:
            self.pending.setdefault(topic, deque()).append(msg)
        self.jobs.extend(self.proc.offload())

    def _hand_until_output(self) -> None:
        """Queued inputs to a processor that does not tick, until one publishes or offloads work: what
        ``_handle_next`` does one at a time, in one loop (most force samples publish nothing)."""
        proc, queued = self.proc, self.queued
        offloads = type(proc).offload is not Processor.offload  # else it never has any
        jobs: list[Job] = []
        while queued:
            topic, msg = queued.popleft()
            if isinstance(msg, DependencyChange):
                outputs = self.hand(topic, msg)
            else:
                try:
                    outputs = proc.handle(topic, msg)
                except Exception:  # as the live runner: logged there, publishes nothing
                    outputs = []
            if offloads:
                jobs = proc.offload()
            if outputs or jobs:
                for out_topic, out in outputs:
                    self.pending.setdefault(out_topic, deque()).append(out)
                self.jobs.extend(jobs)
                return

    def _tick_makes(self, topic: Topic, recorded: Message) -> bool:
        """A tick at the recorded stamp publishes exactly the recorded message: adopt that history."""
        probe = _copy(self.proc)
        outputs = self._call(lambda: probe.tick(recorded.stamp_ns))
        if _first_on(outputs, topic) != recorded:
            return False
        self.proc = probe
        self._take(outputs)
        return True

    def _handle_next(self, topic: Topic, recorded: Message) -> bool:
        """Hand over one input; for a ticking processor whose output then differs, also try the history
        where a silent tick at the recorded stamp came first (its clock shows in the stamps)."""
        in_topic, msg = self.queued.popleft()
        before = _copy(self.proc) if self.ticks else None
        outputs = self.hand(in_topic, msg)
        made = _first_on(outputs, topic)
        ticked = False
        if before is not None and made is not None and made != recorded and \
                not self._call(lambda: before.tick(recorded.stamp_ns)):
            alternative = self.hand(in_topic, msg, before)
            if _first_on(alternative, topic) == recorded:
                self.proc, outputs, ticked = before, alternative, True
        self._take(outputs)
        return ticked

    def pull(self, topic: Topic, recorded: Message) -> tuple[Message | None, bool]:
        """The next message this service publishes on ``topic``; and whether a tick explains it.

        Offloaded work publishes in hand-over order but whenever it finishes: the recorded message
        is either the next immediate output on ``topic`` or the next output of the offloaded work."""
        ticked = False
        while True:
            head = _peek(self.pending, topic)
            if head is not None and head == recorded:
                return self.pending[topic].popleft(), ticked
            done = _peek(self.done, topic)
            if done is not None and done == recorded:
                return self.done[topic].popleft(), ticked
            if self.jobs:
                for out_topic, msg in self._call(self.jobs.popleft()):
                    self.done.setdefault(out_topic, deque()).append(msg)
            elif head is not None:  # the logic published something else here
                return self.pending[topic].popleft(), ticked
            elif self.ticks and self._tick_makes(topic, recorded):
                ticked = True
            elif self.queued and not self.ticks:
                self._hand_until_output()
            elif self.queued:
                ticked = self._handle_next(topic, recorded)
            elif done is not None:  # offloaded work published something else here
                return self.done[topic].popleft(), ticked
            else:
                return None, False

    def drain(self) -> Iterator[tuple[Topic, Message]]:
        """Hand over what is left, finish the offloaded work; yield whatever is still unmatched."""
        while self.queued:
            self._take(self.hand(*self.queued.popleft()))
        while self.jobs:
            for out_topic, msg in self._call(self.jobs.popleft()):
                self.done.setdefault(out_topic, deque()).append(msg)
        for outputs in (self.pending, self.done):
            for topic, msgs in outputs.items():
                for msg in msgs:
                    yield topic, msg


def _peek(outputs: dict[Topic, deque[Message]], topic: Topic) -> Message | None:
    queue = outputs.get(topic)
    return queue[0] if queue else None


class Checker:
    """Feeds recorded messages in log-time order; stops at the first difference.

    When the recording holds the services' liveliness (``rad/<robot>/alive/<service>``, as the
    recorder writes it), a service receives only what was recorded while it was alive, and a
    service that comes back is a fresh process: what a live service missed, the check misses too.
    """

    def __init__(self, composer: Composer, origin_ns: int = 0, tracked: frozenset[str] = frozenset(),
                 starts: Mapping[Life, Start] | None = None) -> None:
        self.composer = composer
        self.names = composer.names
        self.origin_ns = origin_ns
        self.tracked = tracked  # liveliness keys present in the recording
        self.starts = starts or {}  # recorded states, by the life they start
        self.outcome = Outcome()
        self._robots: dict[str, dict[str, _Service]] = {}
        self._lives: dict[tuple[str, str], int] = {}
        self._index = 0
        self._pending: dict[str, deque[_Pending]] = {}  # by key, in recorded order
        self.routes: dict[str, _Route] = {}  # by recorded key (``_route``): read, not written, outside

    def _services(self, robot: str) -> dict[str, _Service]:
        services = self._robots.get(robot)
        if services is None:
            services = {}
            for name in self.names:
                svc = _Service(self.composer.processor(name, robot))
                svc.alive = keys.alive(robot, name) not in self.tracked
                services[name] = svc
            self._robots[robot] = services
        return services

    def _liveliness(self, robot: str, service: str, payload: bytes) -> None:
        try:
            token = msgspec.json.decode(payload, type=Liveliness)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        alive = token.alive
        services = self._services(robot)
        svc = services[service]
        if alive:
            life = self._lives[(robot, service)] = self._lives.get((robot, service), 0) + 1
            restored = self._restored(robot, service, life)
            if restored is not None:
                svc.proc.close()
                svc = services[service] = restored
            elif token.before and not svc.was_alive and (robot, service, life) not in self.starts:
                self.outcome.joined.append(f"{service}[{robot}]")
            elif not svc.alive and svc.was_alive:  # a restart: a new process, fresh state
                fresh = _Service(self.composer.processor(service, robot))  # before the old one closes
                svc.proc.close()  # (what they share, the verifier's child, lives on)
                svc = services[service] = fresh
        svc.was_alive = svc.was_alive or alive
        svc.alive = alive

    def _restored(self, robot: str, service: str, life: int) -> _Service | None:
        """The service started from the state recorded in this life, if any (and if it restores)."""
        start = self.starts.get((robot, service, life))
        if start is None:
            return None
        proc = self.composer.processor(service, robot)
        try:
            proc.restore(start.state.snapshot)
        except (KeyError, ValueError, TypeError) as err:
            why = f"no {err}" if isinstance(err, KeyError) else str(err)
            self.outcome.unrestored.append(f"{service}[{robot}] ({excerpt(why)})")
            proc.close()
            return None
        self.outcome.restored.append(f"{service}[{robot}]")
        return _Service(proc, start)

    def _route(self, recorded_key: str) -> _Route:
        """What to do with a recorded key, worked out once per key."""
        route = self.routes.get(recorded_key)
        if route is None:
            route = self.routes[recorded_key] = self._new_route(recorded_key)
        return route

    def _new_route(self, recorded_key: str) -> _Route:
        key = keys.current(recorded_key)
        try:
            robot, topic = keys.parse(key)
        except ValueError:
            return _IGNORED
        stage = topic[0]
        if stage == LIVELINESS_STAGE and topic[1] in self.names:
            return _Route(key, robot, topic, "liveliness", None, (), False)
        if stage == keys.DEPENDENCY and topic[1] in self.names:
            return _Route(key, robot, topic, "dependency", None, (), False)
        cls = TOPIC_TYPES.get(topic)
        if cls is None or (topic not in INPUT_TOPICS and stage not in self.names):
            return _IGNORED
        services = self._services(robot)  # a service's inputs are its kind's: the same after a restart
        subscribers = tuple(name for name, svc in services.items() if topic in svc.proc.inputs)
        prefetched = any(topic in svc.proc.prefetches for svc in services.values())
        return _Route(key, robot, topic, "input" if topic in INPUT_TOPICS else "output", cls, subscribers,
                      prefetched)

    def lookahead(self, key: str, payload: bytes) -> None:
        """A message read ahead of its ``feed``: shown to the processors that prefetch its topic."""
        route = self._route(key)
        if not route.prefetched:
            return
        try:
            msg = route.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        if msg.robot == route.robot:
            for svc in self._services(route.robot).values():
                if svc.alive and route.topic in svc.proc.prefetches:
                    try:
                        svc.proc.prefetch(route.topic, msg)
                    except Exception:  # a hint that did not work: the turn of the message asks anew
                        continue

    def feed(self, key: str, payload: bytes, log_time_ns: int) -> bool:
        """Take one recorded message; False once a difference is found."""
        self._take(key, payload, log_time_ns)
        return not self._pending or self._settle(log_time_ns)

    def _take(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """An input queued for its subscribers; an output queued to be pulled from its producer."""
        self._index += 1
        route = self.routes.get(key) or self._route(key)
        kind = route.kind
        if kind != "input" and kind != "output":
            if kind == "ignored":
                self.outcome.ignored += 1
            elif kind == "liveliness":
                self._liveliness(route.robot, route.topic[1], payload)
            else:
                self._dependency(route, payload)
            return
        try:
            msg = route.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError):
            msg = None
        if msg is None or msg.robot != route.robot:
            self.outcome.rejected += 1  # a live service rejects it too, before its logic sees it
            return
        if kind == "input":
            self.outcome.inputs += 1
            self._deliver(route, msg)
            return
        producer = self._robots[route.robot][route.topic[0]]
        if self._index <= producer.published.get(route.key, 0):  # made before its recorded state was taken
            self.outcome.carried += 1
            self._deliver(route, msg)
            return
        self.outcome.compared += 1
        pending = _Pending(self._index, log_time_ns, route, msg, producer)
        self._pending.setdefault(route.key, deque()).append(pending)

    def _settle(self, now_ns: int | None) -> bool:
        """Pull the recorded outputs from their producers, each key's in recorded order. One its
        producer has not made yet (nothing published, every input so far handed over) waits for the
        inputs recorded up to ``EARLY_S`` after it (``now_ns`` None: no more will come); anything
        else but the recorded message is the difference (False)."""
        for key in list(self._pending):
            waiting = self._pending[key]
            while waiting:
                head = waiting[0]
                produced, ticked = head.producer.pull(head.route.topic, head.msg)
                self.outcome.ticks += ticked
                if produced is None and now_ns is not None and now_ns - head.log_time_ns <= EARLY_S * 1e9:
                    break  # its input may still come
                if produced != head.msg:
                    self.outcome.difference = Difference(
                        head.index, (head.log_time_ns - self.origin_ns) / 1e9, key, head.msg, produced,
                        [] if produced is None else field_differences(head.msg, produced))
                    return False
                waiting.popleft()
                self._deliver(head.route, produced)
            if not waiting:
                del self._pending[key]
        return True

    def _dependency(self, route: _Route, payload: bytes) -> None:
        """What the watcher's runner told it of a watched service, queued with its inputs (unless its
        recorded state already holds it)."""
        try:
            change = decode(payload, DependencyChange)
        except (msgspec.ValidationError, msgspec.DecodeError):
            self.outcome.rejected += 1
            return
        robot = route.robot
        svc = self._services(robot)[route.topic[1]]
        if svc.alive and change.robot == robot and self._index > svc.published.get(route.key, 0):
            svc.queued.append(((keys.DEPENDENCY, route.topic[1]), change))
            self.outcome.dependencies += 1

    def _deliver(self, route: _Route, msg: Message) -> None:
        services = self._robots[route.robot]
        for name in route.subscribers:
            svc = services[name]
            if svc.alive and self._index > svc.handled.get(route.key, 0):
                svc.queued.append((route.topic, msg))

    def finish(self) -> Outcome:
        """Hand over the inputs after the last recorded output; what they make is counted as trailing.
        Then every processor is closed (a verifier's confidence child ends)."""
        if self.outcome.difference is None and self._settle(None):
            for services in self._robots.values():
                for svc in services.values():
                    self.outcome.trailing += sum(1 for _ in svc.drain())
        for services in self._robots.values():
            for svc in services.values():
                svc.proc.close()
        return self.outcome


def field_differences(recorded: Any, reproduced: Any, limit: int = 8) -> list[tuple[str, Any, Any]]:
    """Paths (``modes[0].params.P2``, ``verdicts[1].margin``) where two messages (or JSON) differ,
    bit for bit."""
    out: list[tuple[str, Any, Any]] = []
    _diff(msgspec.to_builtins(recorded), msgspec.to_builtins(reproduced), "", out, limit)
    return out


def _diff(a: Any, b: Any, path: str, out: list[tuple[str, Any, Any]], limit: int) -> None:
    if len(out) >= limit:
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            _diff(a.get(k, _MISSING), b.get(k, _MISSING), f"{path}.{k}" if path else str(k), out, limit)
    elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, f"{path}[{i}]", out, limit)
    elif not _same(a, b):
        out.append((path, a, b))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


_MISSING = "<absent>"


def _json(value: Any) -> str:
    return msgspec.json.encode(value).decode()


def check_config(rec: Recording, override: str | Path | None) -> Config:
    """The recording's configuration, with an override file's values on top."""
    cfg = recorded_config(rec.metadata(), str(rec.path))
    return cfg if override is None else override_file(cfg, override)


def recorded_topics(rec: Recording) -> frozenset[Topic]:
    """The data topics a recording holds (under their current names)."""
    found = set()
    for channel in rec.summary.channels.values():
        try:
            found.add(keys.parse(keys.current(channel.topic))[1])
        except ValueError:
            continue
    return frozenset(found)


def check_file(path: str | Path, compose: Compose, override: str | Path | None = None,
               artifacts: dict[str, Path] | None = None) -> Outcome:
    """Check a recording with its own configuration (``override`` on top) and its own artifacts
    (or ``artifacts``, by role; without either, the configured model's), re-running the services
    ``compose`` builds for them."""
    import tempfile

    from radrv.record.artifacts import unpack_artifacts

    with Recording(path) as rec, tempfile.TemporaryDirectory(prefix="radrv-check-") as tmp:
        cfg = check_config(rec, override)
        stats = rec.summary.statistics
        pinned = artifacts if artifacts is not None else unpack_artifacts(rec, Path(tmp))
        tracked = frozenset(c.topic for c in rec.summary.channels.values()
                            if c.topic.split("/")[2:3] == [LIVELINESS_STAGE])
        origin = stats.message_start_time if stats else 0
        starts = recorded_starts(rec)

        def run(messages: Iterator[Item], straight: bool) -> Outcome:
            checker = Checker(compose(cfg, pinned, recorded_topics(rec)), origin, tracked, starts)
            for key, log_time, payload in _read_ahead(messages, checker):
                if not checker.feed(key, payload, log_time):
                    break
            if straight:  # a difference stands only if the rest is in order too (else OutOfOrder)
                for _ in messages:
                    pass
            return checker.finish()

        try:
            return run(sorted_file_order(rec), True)  # read straight through: a fraction of the merge's cost
        except OutOfOrder:
            merged = ((channel.topic, message.log_time, message.data)
                      for _s, channel, message in rec.messages())
            return run(merged, False)  # written out of order: again, merged into log-time order


def _read_ahead(messages: Iterator[Item], checker: Checker) -> Iterator[Item]:
    """The messages in order, each shown to ``checker.lookahead`` when read, up to
    ``LOOKAHEAD_S`` of log time (and ``LOOKAHEAD_MESSAGES``) before its turn."""
    ahead: deque[Item] = deque()
    horizon_ns = LOOKAHEAD_S * 1e9
    routes = checker.routes
    for item in messages:
        route = routes.get(item[0])
        if route is None or route.prefetched:
            checker.lookahead(item[0], item[2])
        ahead.append(item)
        if len(ahead) > LOOKAHEAD_MESSAGES or item[1] - ahead[0][1] > horizon_ns:
            yield ahead.popleft()
            while ahead and (len(ahead) > LOOKAHEAD_MESSAGES or item[1] - ahead[0][1] > horizon_ns):
                yield ahead.popleft()
    yield from ahead


def check_recording(path: str | Path, compose: Compose, override: str | Path | None = None) -> int:
    """The CLI's ``--check``: one report, exit status 1 on a difference."""
    out = check_file(path, compose, override)
    summary = (f"{out.inputs} inputs, {out.compared} outputs compared ({out.ticks} from ticks), "
               f"{out.rejected} rejected inputs, {out.ignored} other messages")
    if out.dependencies:
        summary += f", {out.dependencies} losses and returns of watched services"
    if out.restored:
        print(f"{', '.join(out.restored)} started from the state recorded as they appeared "
              f"({out.carried} outputs made before it taken as made)")
    if out.joined:
        print(f"note: {', '.join(out.joined)} ran before the recording started, with no state recorded: "
              f"state from messages the file does not hold may show as differences")
    if out.unrestored:
        print(f"note: the state recorded for {'; '.join(out.unrestored)} does not restore: checked from a "
              f"fresh start, so state from messages the file does not hold may show as differences")
    if out.difference is not None:
        print(out.difference.describe())
        print(f"after {summary}")
        return 1
    tail = f"; {out.trailing} further outputs from inputs after the recording's last" if out.trailing else ""
    print(f"{path}: reproduces exactly: {summary}{tail}")
    return 0
