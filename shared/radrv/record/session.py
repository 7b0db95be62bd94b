"""What a recorded session shows, per robot, read in one streaming pass (``radrv report``'s data).

Only what a report draws is kept: every transition, controller state, command, estimate, verdict set
and conformance message (a few a second), and the force as a min/max envelope over time bins that
widen as the recording grows; the 1 kHz samples themselves are never held. Every payload is decoded
as the services decode it, so what they would refuse is listed as rejected.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec

from radrv.record.reader import Recording
from radrv.runtime import keys
from radrv.runtime.keys import Topic
from radrv.runtime.messages import (
    TOPIC_TYPES,
    Command,
    Conformance,
    ControllerState,
    Estimate,
    Message,
    ServiceState,
    TrajectoryProgress,
    Transition,
    Utterance,
    VerdictSet,
    Wrench,
    decode,
)

ENVELOPE_BINS = 2000  # force bins kept at most: more than a page's pixels across
FIRST_BIN_NS = 10_000_000
MAX_REJECTED_KEPT = 200  # listed one by one; all of them are counted
Progress = Callable[[int, int], None]  # (messages read, messages in the file)
WORLD_TYPES = (Wrench, TrajectoryProgress, ControllerState, Utterance)  # what the robot and its user say


class Envelope:
    """Min and max of a signal per time bin; when there are too many bins, neighbours merge and the
    bin width doubles, so memory stays bounded whatever the length of the recording."""

    def __init__(self, max_bins: int = ENVELOPE_BINS, width_ns: int = FIRST_BIN_NS) -> None:
        self.max_bins, self.width_ns = max_bins, width_ns
        self.bins: dict[int, tuple[float, float]] = {}
        self.samples = 0

    def add(self, t_ns: int, value: float) -> None:
        self.samples += 1
        index = t_ns // self.width_ns
        old = self.bins.get(index)
        self.bins[index] = (value, value) if old is None else (min(old[0], value), max(old[1], value))
        if len(self.bins) > self.max_bins:
            merged: dict[int, tuple[float, float]] = {}
            for i, (low, high) in self.bins.items():
                prev = merged.get(i // 2)
                merged[i // 2] = (low, high) if prev is None else (min(prev[0], low), max(prev[1], high))
            self.bins, self.width_ns = merged, self.width_ns * 2

    def series(self) -> tuple[list[int], list[float], list[float]]:
        """(bin start ns, min, max), in time order."""
        order = sorted(self.bins)
        return ([i * self.width_ns for i in order], [self.bins[i][0] for i in order],
                [self.bins[i][1] for i in order])


@dataclass
class RobotData:
    """One robot's decisions and what led to them, as recorded."""

    robot: str
    transitions: list[Transition] = field(default_factory=list)
    states: list[ControllerState] = field(default_factory=list)
    commands: list[Command] = field(default_factory=list)
    estimates: list[Estimate] = field(default_factory=list)
    verdicts: dict[int, VerdictSet] = field(default_factory=dict)  # per estimate, its latest set
    conformance: list[Conformance] = field(default_factory=list)
    completed: int = 0  # trajectories the world reported complete
    episodes: int = 0  # dressing attempts started (highest episode number seen + 1)
    force: Envelope = field(default_factory=Envelope)  # |force| in N
    # the session's span: of the world's own messages (the services speak before the robot starts and
    # the adapter re-sends after it stopped), of every message for a recording without them
    span: tuple[int, int] | None = None
    world_span: tuple[int, int] | None = None

    @property
    def first_ns(self) -> int | None:
        span = self.world_span or self.span
        return None if span is None else span[0]

    @property
    def last_ns(self) -> int | None:
        span = self.world_span or self.span
        return None if span is None else span[1]

    def add(self, msg: Message) -> None:
        stamp = msg.stamp_ns
        self.span = _widen(self.span, stamp)
        if isinstance(msg, WORLD_TYPES):
            self.world_span = _widen(self.world_span, stamp)
        if isinstance(msg, Wrench):
            f = msg.force
            self.force.add(stamp, math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z))
        elif isinstance(msg, TrajectoryProgress):
            self.episodes = max(self.episodes, msg.episode + 1)
            self.completed += msg.complete
        elif isinstance(msg, ControllerState):
            self.episodes = max(self.episodes, msg.episode + 1)
            self.states.append(msg)
        elif isinstance(msg, Transition):
            self.transitions.append(msg)
        elif isinstance(msg, Command):
            self.commands.append(msg)
        elif isinstance(msg, Estimate):
            self.estimates.append(msg)
        elif isinstance(msg, VerdictSet):
            # the fast set, then the same with its confidences: the complete one replaces it
            self.verdicts[msg.estimate_seq] = msg
        elif isinstance(msg, Conformance):
            self.conformance.append(msg)


def _widen(span: tuple[int, int] | None, stamp: int) -> tuple[int, int]:
    return (stamp, stamp) if span is None else (min(span[0], stamp), max(span[1], stamp))


@dataclass(frozen=True)
class Rejected:
    log_time_ns: int
    key: str
    reason: str


@dataclass
class Session:
    """A recording's robots, what in it would be refused, and what it says about itself."""

    path: Path
    metadata: dict[str, dict[str, str]]
    robots: dict[str, RobotData]
    messages: int  # messages read
    first_log_ns: int  # when the recorder wrote its first message (its clock, not the stamps')
    rejected: list[Rejected]  # the first MAX_REJECTED_KEPT
    rejected_count: Counter[str]  # per key, all of them
    service_counters: dict[tuple[str, str], dict[str, Any]]  # (robot, service) -> its last recorded counters

    @property
    def start_ns(self) -> int:
        return min((r.first_ns for r in self.robots.values() if r.first_ns is not None), default=0)

    @property
    def end_ns(self) -> int:
        return max((r.last_ns for r in self.robots.values() if r.last_ns is not None), default=0)


def read_session(path: str | Path, progress: Progress | None = None, every: int = 50_000) -> Session:
    """Fold every message of a finished recording; ``progress(read, total)`` every ``every`` messages."""
    with Recording(path) as rec:
        stats = rec.summary.statistics
        total = stats.message_count if stats else 0
        fold = _Fold()
        for topic, log_time, data in rec.scan():  # in file order: per key, as written
            fold.take(topic, data, log_time)
            if progress is not None and fold.read % every == 0:
                progress(fold.read, total)
        if progress is not None and fold.read >= every:
            progress(fold.read, total)
        return Session(Path(path), rec.metadata(), dict(sorted(fold.robots.items())), fold.read,
                       fold.first_log_ns or 0, fold.rejected, fold.rejected_count, fold.counters)


Route = tuple[str, str, Topic, type[Message] | None]  # (key, robot, topic, message type)


class _Fold:
    """The per-message work of ``read_session``; what a key is (robot, topic, type) is worked out
    once per channel."""

    def __init__(self) -> None:
        self.robots: dict[str, RobotData] = {}
        self.rejected: list[Rejected] = []
        self.rejected_count: Counter[str] = Counter()
        self.counters: dict[tuple[str, str], dict[str, Any]] = {}
        self.read = 0
        self.first_log_ns: int | None = None
        self._routes: dict[str, Route | None] = {}  # by recorded key
        self._state = msgspec.json.Decoder(ServiceState)

    def _route(self, topic_name: str) -> Route | None:
        key = keys.current(topic_name)
        try:
            robot, topic = keys.parse(key)
        except ValueError:
            return None  # liveliness, fleet tokens, a ROS robot's own keys: not the session's story
        return key, robot, topic, TOPIC_TYPES.get(topic)

    def take(self, topic_name: str, data: bytes, log_time_ns: int) -> None:
        self.read += 1
        if self.first_log_ns is None:
            self.first_log_ns = log_time_ns
        if topic_name not in self._routes:
            self._routes[topic_name] = self._route(topic_name)
        route = self._routes[topic_name]
        if route is None:
            return
        key, robot, topic, cls = route
        if cls is None:
            if topic[0] == keys.STATE:
                try:
                    state = self._state.decode(data)
                except msgspec.MsgspecError:
                    return
                self.counters[(robot, state.service)] = state.counters
            return
        try:
            msg = decode(data, cls)
        except msgspec.MsgspecError as err:
            self._reject(key, log_time_ns, str(err))
            return
        if msg.robot != robot:
            self._reject(key, log_time_ns, f"robot {msg.robot!r} on {robot!r}'s key")
            return
        data_of = self.robots.get(robot)
        if data_of is None:
            data_of = self.robots[robot] = RobotData(robot)
        data_of.add(msg)

    def _reject(self, key: str, log_time_ns: int, reason: str) -> None:
        self.rejected_count[key] += 1
        if len(self.rejected) < MAX_REJECTED_KEPT:
            self.rejected.append(Rejected(log_time_ns, key, reason[:200]))
