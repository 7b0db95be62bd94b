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
    VerdictSet,
    Wrench,
    decode,
)

ENVELOPE_BINS = 2000  # force bins kept at most: more than a page's pixels across
FIRST_BIN_NS = 10_000_000
MAX_REJECTED_KEPT = 200  # listed one by one; all of them are counted
Progress = Callable[[int, int], None]  # (messages read, messages in the file)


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
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, msg: Message) -> None:
        stamp = msg.stamp_ns
        self.first_ns = stamp if self.first_ns is None else min(self.first_ns, stamp)
        self.last_ns = stamp if self.last_ns is None else max(self.last_ns, stamp)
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
    robots: dict[str, RobotData] = {}
    rejected: list[Rejected] = []
    rejected_count: Counter[str] = Counter()
    counters: dict[tuple[str, str], dict[str, Any]] = {}
    state_decoder = msgspec.json.Decoder(ServiceState)
    with Recording(path) as rec:
        stats = rec.summary.statistics
        total = stats.message_count if stats else 0
        metadata = rec.metadata()
        read = 0
        for _schema, channel, message in rec.messages():
            read += 1
            if progress is not None and read % every == 0:
                progress(read, total)
            key = keys.current(channel.topic)
            try:
                robot, topic = keys.parse(key)
            except ValueError:
                continue  # liveliness, fleet tokens, a ROS robot's own keys: not the session's story
            cls = TOPIC_TYPES.get(topic)
            if cls is None:
                if topic[0] == keys.STATE:
                    try:
                        state = state_decoder.decode(message.data)
                    except msgspec.MsgspecError:
                        continue
                    counters[(robot, state.service)] = state.counters
                continue
            reason = ""
            try:
                msg = decode(message.data, cls)
            except msgspec.MsgspecError as err:
                reason = str(err)
            else:
                if msg.robot != robot:
                    reason = f"robot {msg.robot!r} on {robot!r}'s key"
            if reason:
                rejected_count[key] += 1
                if len(rejected) < MAX_REJECTED_KEPT:
                    rejected.append(Rejected(message.log_time, key, reason[:200]))
                continue
            robots.setdefault(robot, RobotData(robot)).add(msg)
        if progress is not None and read >= every:
            progress(read, total)
    return Session(Path(path), metadata, dict(sorted(robots.items())), read, rejected, rejected_count,
                   counters)
