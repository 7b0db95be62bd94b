"""The shape every service's logic has, so one piece of logic runs live, in-process and in tests.

A ``Processor`` consumes decoded messages of its input topics and returns the messages to publish;
it opens no Zenoh session and reads no clock (time comes in with the messages and with ``tick``).
Its drivers are the Zenoh service runner (``radrv.runtime.service``), the in-process ``LocalBus``
below (``radrv evaluate``, the session generator, tests) and ``replay --check``
(``radrv.record.check``). Every hook a driver may call is declared here with its default, so drivers
call methods instead of probing for attributes.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from radrv.runtime.messages import Message

Topic = tuple[str, str]
Output = tuple[Topic, Message]
Job = Callable[[], list[Output]]


@dataclass(frozen=True)
class RawSample:
    """A sample on a key outside radrv's own (a ROS 2 robot's topic): bytes in a foreign format."""

    key: str
    payload: bytes
    attachment: bytes | None = None
    reliable: bool = True  # best effort for sensor streams, which drop rather than wait


class Processor:
    """Base of every service's logic: ``handle`` is required, the other hooks have defaults.

    - ``tick_period_s``: call ``tick`` this often, in the processor's clock time (a sped-up clock
      ticks more often in wall time); ``None``: the service runner never ticks it. ``LocalBus``
      ticks on its caller's time grid: every processor at the first step, then each at the first
      step at or after its next period (on every step if the period is shorter), as the runner
      would; a processor without a period only at the first.
    - ``offload()``: work taken out of ``handle``/``tick`` (the verifier's Monte Carlo) that the
      service runner runs on a helper thread, publishing the results in hand-over order; what it
      takes, ``tick`` no longer does. ``LocalBus`` never calls it, so ``tick`` does that work inline.
    - ``prefetches``/``prefetch()``: inputs a processor is glad to see ahead of time, and what it
      starts for one (``replay --check`` reads ahead in the recording: the verifier has its Monte
      Carlo work begun in its child). It may only start work: what ``handle`` returns for that
      input, or any other, stays the same.
    - ``snapshot()``/``restore()``: the state the service's queryable answers, and (for a processor
      whose state is worth keeping across a restart, the estimator) the way back from it.
    - ``close()``: called once when the driver stops, after the last input; e.g. the verifier
      releases its confidence process.
    - ``raw_inputs``/``handle_raw()``, ``raw_outputs()``, ``tokens()``: for a processor that speaks a
      foreign wire format on keys outside radrv's (the ROS 2 bridge): the key expressions it
      subscribes to as they are, what it makes of one sample (a ``ValueError`` refuses it, counted
      and logged with its reason), the foreign samples it has made since the last call (the driver
      puts them after every call), and the liveliness tokens it holds besides its own (the ROS
      graph's), given the session's Zenoh id.
    - ``notices()``: warnings the logic wants said (it has no log of its own), drained after every
      call; the service runner logs them.
    - ``watches``/``dependency()``: services of the same robot the logic depends on, and what it
      does when one is lost or comes back (the adapter goes safe, the controller treats a lost
      adapter as a silent one). The service runner follows their liveliness tokens and, with
      ``stale_after_s``, their heartbeats: a watched service silent (or that far behind its inputs)
      for longer is lost too, though its process lives. In-process drivers have neither and never
      call it: there, every service is alive.
    """

    name: str  # service name: "observer", "estimator", ...
    inputs: tuple[Topic, ...] = ()  # topics it subscribes to (for its own robot)
    tick_period_s: float | None = None
    watches: tuple[str, ...] = ()  # services (same robot) whose liveliness it depends on
    stale_after_s: float | None = None  # a watched service is lost after this long without a heartbeat
    raw_inputs: tuple[str, ...] = ()  # key expressions outside radrv's own, subscribed as they are
    prefetches: tuple[Topic, ...] = ()  # inputs it can start work on ahead of time (``prefetch``)

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        """React to one input message; return what to publish, in order."""
        raise NotImplementedError

    def tick(self, now_ns: int) -> list[Output]:
        """Advance time (timeouts, periodic samples); return what to publish."""
        return []

    def handle_raw(self, key: str, payload: bytes, attachment: bytes | None, now_ns: int) -> list[Output]:
        """One sample on a raw input, received at ``now_ns``; return what to publish."""
        raise NotImplementedError

    def raw_outputs(self) -> list[RawSample]:
        """Foreign samples made since the last call, in order."""
        return []

    def tokens(self, zid: str) -> list[str]:
        """Liveliness tokens to hold besides the service's own, for a session with Zenoh id ``zid``."""
        return []

    def notices(self) -> list[str]:
        """What the logic found worth a warning since the last call (a driver logs them)."""
        return []

    def prefetch(self, topic: Topic, msg: Message) -> None:
        """An input of ``prefetches`` it will probably be handed later: start slow work for it."""

    def offload(self) -> list[Job]:
        """Pending slow work, as jobs a driver may run off its input path, in this order."""
        return []

    def snapshot(self) -> dict[str, Any]:
        """Current state, answered by the service's queryable (JSON-serialisable)."""
        return {}

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Resume from an earlier ``snapshot()``; a processor without lasting state refuses."""
        raise ValueError(f"the {self.name} keeps no state to restore")

    def close(self) -> None:
        """Release what the processor holds; called once, after the last input and before the
        state is saved a last time (``snapshot`` still answers). A job ``offload`` gave may still be
        running: it should end soon now, failing if need be (its result is dropped)."""

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        """A watched service came back (``alive``) or was lost, at ``now_ns`` in the processor's
        clock; ``why``: its liveliness token went, or it is stale (said how); return what to publish."""
        return []


def due(now_ns: int, at_ns: float) -> bool:
    """Whether a tick planned ``at_ns`` is due at ``now_ns`` (a time grid's steps are rounded to
    whole ns: within half of one, a step is on time)."""
    return now_ns + 0.5 >= at_ns


def next_tick_ns(now_ns: int, period_s: float | None) -> float:
    """After a tick at ``now_ns``: the next multiple of the period (missed ones skipped, the grid
    kept, as the service runner does); never again without a period."""
    if period_s is None:
        return math.inf
    period_ns = period_s * 1e9
    return ((now_ns + 0.5) // period_ns + 1) * period_ns


class LocalBus:
    """Deterministic in-process delivery: FIFO, subscribers in registration order, no threads.

    ``evaluate`` and the session generator run the services' logic through it; it records every
    message so a run can be compared with a recording.
    """

    def __init__(self, processors: Sequence[Processor], record: bool = False) -> None:
        self.processors = list(processors)
        self.log: list[Output] = []
        self._record = record
        self._queue: deque[Output] = deque()
        # each processor's next tick (ns), by identity: drivers may add processors as they go, and
        # one added later ticks at its first step, as a service that starts late
        self._due: dict[int, float] = {}
        self._wired: tuple[Processor, ...] = ()  # the processors ``_subscribers`` was built for
        self._wired_list: list[Processor] = []  # the same, to compare ``processors`` with
        self._subscribers: dict[Topic, list[Processor]] = {}
        self._schedule: tuple[tuple[Processor, int, float | None], ...] = ()  # (it, its id, its period)

    def _wire(self) -> None:
        """Each topic's subscribers in registration order, again whenever ``processors`` changed
        (drivers and tests add and swap them between steps)."""
        if self.processors != self._wired_list:  # element by element, by identity first: cheap
            self._wired_list = list(self.processors)
            self._wired = procs = tuple(self.processors)
            self._subscribers = {}
            for proc in procs:
                for topic in proc.inputs:
                    self._subscribers.setdefault(topic, []).append(proc)
            self._schedule = tuple((p, id(p), p.tick_period_s) for p in procs)

    def publish(self, outputs: Iterable[Output]) -> None:
        self._wire()
        self._deliver(outputs)

    def _deliver(self, outputs: Iterable[Output]) -> None:
        queue, subscribers = self._queue, self._subscribers
        queue.extend(outputs)
        while queue:  # ``hand`` of one message at a time, until none is left (inlined: the hot path)
            topic, msg = queue.popleft()
            if self._record:
                self.log.append((topic, msg))
            for proc in subscribers.get(topic, ()):
                queue.extend(proc.handle(topic, msg))

    def tick(self, now_ns: int, besides: Processor | None = None) -> float | None:
        """Tick every processor due at ``now_ns`` (but ``besides``), delivering what each publishes.
        ``None`` if any did, else when the next of them is due (ns; ``inf``: never)."""
        self._wire()
        planned = self._due
        published = False
        soonest = math.inf
        for proc, key, period_s in self._schedule:
            if proc is besides:
                continue
            at = planned.get(key, 0.0)
            if due(now_ns, at):
                at = planned[key] = next_tick_ns(now_ns, period_s)
                outputs = proc.tick(now_ns)
                if outputs:
                    published = True
                    self._deliver(outputs)
            if at < soonest:
                soonest = at
        return None if published else soonest

    def next_tick(self, besides: Processor) -> float:
        """When (ns) a processor other than ``besides`` is next due (``inf``: none ever again)."""
        self._wire()
        planned = self._due
        return min([planned.get(id(p), 0.0) for p in self._wired if p is not besides], default=math.inf)

    def hand(self, outputs: Iterable[Output]) -> list[Output]:
        """Each message to its subscribers, once: what they publish comes back, not delivered."""
        self._wire()
        made: list[Output] = []
        for topic, msg in outputs:
            if self._record:
                self.log.append((topic, msg))
            for proc in self._subscribers.get(topic, ()):
                made.extend(proc.handle(topic, msg))
        return made

    @property
    def recording(self) -> bool:
        """Whether every message delivered is kept in ``log``."""
        return self._record

    def subscribers(self, topic: Topic) -> list[Processor]:
        self._wire()
        return list(self._subscribers.get(topic, ()))

    def run(self, period_ns: float, done: Callable[[], bool], max_steps: int,
            on_step: Callable[[int], None] | None = None) -> int:
        """The in-process session loop: tick at ``k * period_ns`` for k = 0, 1, ... until ``done()``
        or ``max_steps`` ticks; ``on_step(now_ns)`` after each (e.g. to write ``log`` out). Returns
        the number of ticks."""
        k = 0
        while k < max_steps and not done():
            now = round(k * period_ns)
            self.tick(now)
            if on_step is not None:
                on_step(now)
            k += 1
        return k

    def close(self) -> None:
        """Call every processor's ``close()`` in order, as the service runner does at stop.

        One failing does not keep the others from closing; the first error is raised afterwards.
        """
        first: Exception | None = None
        for proc in self.processors:
            try:
                proc.close()
            except Exception as err:  # re-raised below, once the rest are closed
                first = first or err
        if first is not None:
            raise first
