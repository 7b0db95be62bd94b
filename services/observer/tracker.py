"""The observer: tags raw inputs and tracks the paper's abstract state s0..s9 from them.

Every tagged event is published as a TaggedEvent; every abstract transition the events make
observable as a Transition (self-loops included: a segment done with no snag is s0 -> s0). The
observer sees what a real one would: force samples, trajectory progress, the controller's published
state and the chat; never the simulator's ground truth.

The observer recognises events in its inputs; the model instance's observation file
(``rad_snag.observe.toml``) says which abstract step each event makes from which state, and an
event with no rule for the current state moves nothing. The events:
  snag_suspected, snag_detected, snag_cleared   excess force held above / below its thresholds
  escalation      the hard force limit, the user's "stop", or the controller's abort on repeated
                  reports of pain or discomfort (a report of pain alone only slows the robot down)
  segment_done    a segment ended with no other step in it | trajectory_complete
  help_given, cannot_help   the user's answer, counted only if said after the current state began
                  (the chat is its own publisher and arrives late: "I can't" to one request may
                  come after the controller has asked again)
  mitigation, hri, autonomous, abort, home   the controller's mode, as it changes to it
  attempt_failed  a further autonomous attempt | resumed  dressing again | new_episode
The observer publishes what it sees, also steps the model cannot make (rules the observation file
marks as such: an abort commanded during dressing, autonomous recovery started while the user is
asked, a trajectory completed at a snag, an escalation the controller does not abort; no state is
a dead end while the world goes on): with a conformance monitor
(``radrv.runtime.conformance``) each transition says whether the verified model can make it, and
each one it cannot is also published on ``observer/conformance``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import ObserverSection
from radrv.runtime.conformance import ConformanceMonitor
from radrv.runtime.instance import Instance
from radrv.runtime.messages import (
    SPEED_MODES,
    Conformance,
    ControllerState,
    Message,
    SpeedMode,
    TaggedEvent,
    TrajectoryProgress,
    Transition,
    Utterance,
    Wrench,
)
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.observer.tagging import ForceTagger, classify

EVENTS = frozenset({
    "snag_suspected", "snag_detected", "snag_cleared", "escalation", "segment_done", "trajectory_complete",
    "help_given", "cannot_help", "mitigation", "hri", "autonomous", "attempt_failed", "abort", "home",
    "resumed", "new_episode"})  # what the observer recognises; the observation file's rules say what they do
_sqrt, _isfinite = math.sqrt, math.isfinite  # per force sample: one lookup each
_ESCALATING_REACTIONS = ("force_limit", "pain_abort", "discomfort_abort")
_CAUSES = {"snag_cleared": "force_cleared", "home": "at_home", "hri": "hri_requested",
           "autonomous": "autonomous_started", "mitigation": "controller_stopped"}  # an event's own cause


class AbstractStateTracker:
    """The abstract state and the bookkeeping that turns events into exactly one step per segment."""

    def __init__(self, instance: Instance) -> None:
        self.instance = instance
        self.state = instance.initial
        self.seq = 0
        self.episode: int | None = None
        self.segment_stepped = False  # this segment already made its step out of a dressing state
        self.attempt = 0  # last autonomous attempt number seen in autonomous recovery
        self.mode = ""
        self.entered_ns = 0  # stamp of the transition into the current state
        # the speed the controller last dressed at (compliant until it says: its fallback), and the
        # one in force when the current state was entered: the next step's evidence is credited to
        # it (a segment's snag risk is the speed's it started at)
        self.dressing_mode: SpeedMode = "compliant"
        self.step_mode: SpeedMode = "compliant"

    def go(self, dst: int, stamp_ns: int, cause: str, robot: str, conforms: bool = True) -> Transition:
        src = self.state
        self.state = dst
        self.entered_ns = stamp_ns
        dressing = self.instance.dressing
        if src in dressing:
            self.segment_stepped = True
        elif dst in dressing:
            self.segment_stepped = False
        name = self.instance.name
        msg = Transition(robot=robot, stamp_ns=stamp_ns, seq=self.seq, src=src, dst=dst,
                         src_name=name(src), dst_name=name(dst), cause=cause, mode=self.step_mode,
                         conforms=conforms)
        self.seq += 1
        self.step_mode = self.dressing_mode
        return msg


class ObserverLogic(Processor):
    """Processor: Wrench, TrajectoryProgress, ControllerState, Utterance in; TaggedEvent, Transition out."""

    name = "observer"
    inputs: tuple[Topic, ...] = (keys.WRENCH, keys.TRAJECTORY, keys.CONTROLLER_STATE, keys.UTTERANCE)

    def __init__(self, robot: str, config: ObserverSection, instance: Instance,
                 monitor: ConformanceMonitor | None = None) -> None:
        self.robot = keys.check_robot_id(robot)
        unknown = sorted({event for event, _ in instance.rules} - EVENTS)
        if unknown:
            raise RadrvError(f"observation file: the observer recognises no event {unknown[0]!r} "
                             f"(it does: {', '.join(sorted(EVENTS))})")
        self.config = config
        self.force = ForceTagger(config)
        self._update = self.force.update
        self.tracker = AbstractStateTracker(instance)
        self.rules = instance.rules
        self.monitor = monitor  # None: every step is taken to conform (nothing to check it against)
        self.events = 0

    # -- helpers -------------------------------------------------------------------------------
    def _event(self, stamp_ns: int, kind: str, source: Any, value: float = 0.0, detail: str = "") -> Output:
        self.events += 1
        return keys.EVENT, TaggedEvent(robot=self.robot, stamp_ns=stamp_ns, kind=kind, source=source,
                                       value=value, detail=detail)

    def _go(self, dst: int, stamp_ns: int, cause: str) -> list[Output]:
        """The transition to ``dst``, and the conformance violation it is, if the model cannot make it."""
        expected = self.monitor.step(dst) if self.monitor is not None else None
        src = self.tracker.state
        step = self.tracker.go(dst, stamp_ns, cause, self.robot, conforms=expected is None)
        out: list[Output] = [(keys.TRANSITION, step)]
        if expected is not None:
            out.append((keys.CONFORMANCE, Conformance(robot=self.robot, stamp_ns=stamp_ns, seq=step.seq,
                                                      src=src, dst=dst, expected=expected, cause=cause)))
        return out

    def _ruled(self, event: str) -> bool:
        return (event, self.tracker.state) in self.rules

    def _apply(self, event: str, stamp_ns: int, cause: str = "") -> list[Output]:
        """The steps the rule for ``event`` in the current state makes (none without a rule)."""
        rule = self.rules.get((event, self.tracker.state))
        if rule is None:
            return []
        cause = rule.cause or cause or _CAUSES.get(event, event)
        return [out for dst in rule.path for out in self._go(dst, stamp_ns, cause)]

    def _escalate(self, stamp_ns: int, cause: str) -> list[Output]:
        if not self._ruled("escalation"):
            return []
        return [self._event(stamp_ns, "escalation", "force" if cause == "hard_limit" else "chat",
                            detail=cause), *self._apply("escalation", stamp_ns, cause)]

    # -- inputs --------------------------------------------------------------------------------
    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        take = _TAKES.get(type(msg))  # by exact type: a hundred times a second, and a message is final
        if take is None:
            raise ValueError(f"observer: unexpected message on {'/'.join(topic)}")
        return take(self, msg)

    def _wrench(self, msg: Wrench) -> list[Output]:
        f = msg.force
        return self.force_sample(msg.stamp_ns, f.x, f.y, f.z)

    def force_sample(self, stamp_ns: int, x: float, y: float, z: float) -> list[Output]:
        """A Wrench's force: what a Wrench with it makes the observer publish (the closed loop hands
        its simulated samples over this way, without making the message only to take it apart)."""
        magnitude = _sqrt(x * x + y * y + z * z)
        if not _isfinite(magnitude):
            raise ValueError("force: components must be finite")
        events = self._update(stamp_ns, magnitude)
        if not events:
            return []
        out: list[Output] = []
        for ev in events:
            out.append(self._event(stamp_ns, ev.kind, "force", ev.excess_n))
            if ev.kind == "hard_limit":
                out.extend(self._escalate(stamp_ns, "hard_limit"))
            else:
                out.extend(self._apply(ev.kind, stamp_ns))
        return out

    def _progress(self, msg: TrajectoryProgress) -> list[Output]:
        out: list[Output] = []
        tr = self.tracker
        if msg.segment_done:
            out.append(self._event(msg.stamp_ns, "segment_done", "trajectory", float(msg.segment)))
            if not tr.segment_stepped:
                out.extend(self._apply("segment_done", msg.stamp_ns))
            tr.segment_stepped = False
        if msg.complete and self._ruled("trajectory_complete"):
            out.append(self._event(msg.stamp_ns, "trajectory_complete", "trajectory"))
            out.extend(self._apply("trajectory_complete", msg.stamp_ns))
        return out

    def _utterance(self, msg: Utterance) -> list[Output]:
        intent = classify(msg, self.config.intent_confidence)
        out = [self._event(msg.stamp_ns, intent.name, "chat", intent.confidence, msg.text)]
        if intent.name == "stop":
            out.extend(self._escalate(msg.stamp_ns, intent.name))
        elif intent.name in ("help_given", "cannot_help") and msg.stamp_ns > self.tracker.entered_ns:
            out.extend(self._apply(intent.name, msg.stamp_ns))
        return out

    def _controller(self, msg: ControllerState) -> list[Output]:
        tr = self.tracker
        out: list[Output] = []
        if msg.mode != tr.mode:
            out.append(self._event(msg.stamp_ns, f"mode_{msg.mode}", "controller", msg.speed_scale,
                                   msg.reactive))
        new_episode = tr.episode is not None and msg.episode > tr.episode
        first = tr.episode is None and tr.seq == 0
        tr.episode = msg.episode
        tr.mode = msg.mode
        t, mode = msg.stamp_ns, msg.mode
        if mode == "abort":
            if msg.reactive in _ESCALATING_REACTIONS:
                out.extend(self._escalate(t, msg.reactive))
            out.extend(self._apply("abort", t))
        elif mode in ("home", "mitigation", "hri"):
            out.extend(self._apply(mode, t))
        elif mode == "autonomous":
            if self._ruled("autonomous"):
                tr.attempt = msg.attempt
                out.extend(self._apply("autonomous", t))
            elif msg.attempt > tr.attempt and self._ruled("attempt_failed"):
                tr.attempt = msg.attempt
                out.extend(self._apply("attempt_failed", t))
        elif mode in ("nominal", "compliant"):
            if first:  # the first word of the controller: the speed the robot started at
                tr.step_mode = mode
            tr.dressing_mode = mode
            out.extend(self._apply("resumed", t))
            if new_episode:
                out.extend(self._apply("new_episode", t))
        return out

    def snapshot(self) -> dict[str, Any]:
        tr, force = self.tracker, self.force
        return {"state": tr.state, "state_name": tr.instance.name(tr.state), "episode": tr.episode,
                "transitions": tr.seq, "events": self.events, "excess_n": force.excess,
                "baseline_n": force.baseline, "controller_mode": tr.mode,
                "nonconforming": self.monitor.violations if self.monitor is not None else None,
                # what a restart needs beyond the above: the bookkeeping and the force filter
                "segment_stepped": tr.segment_stepped, "attempt": tr.attempt, "entered_ns": tr.entered_ns,
                "dressing_mode": tr.dressing_mode, "step_mode": tr.step_mode, "force": force.state()}

    def restore(self, snap: dict[str, Any]) -> None:
        """Resume where the snapshot was: the abstract state and its bookkeeping, and the force
        baseline (restarted from the current force in the middle of a snag, it would hide it)."""
        tr = self.tracker
        state = int(snap["state"])
        if state not in tr.instance.names:
            raise ValueError(f"snapshot state: {state} is not a state of the model")
        tr.state, tr.seq, tr.mode = state, int(snap["transitions"]), str(snap["controller_mode"])
        tr.episode = None if snap["episode"] is None else int(snap["episode"])
        tr.segment_stepped, tr.attempt = bool(snap["segment_stepped"]), int(snap["attempt"])
        tr.entered_ns, self.events = int(snap["entered_ns"]), int(snap["events"])
        tr.dressing_mode = _speed_mode(snap.get("dressing_mode", "compliant"))
        tr.step_mode = _speed_mode(snap.get("step_mode", tr.dressing_mode))
        self.force.restore(snap["force"])
        if self.monitor is not None:  # the counters are not observed: every model state of it
            self.monitor.possible = self.monitor.shape.states_at(state)
            self.monitor.violations = int(snap["nonconforming"] or 0)


def _speed_mode(value: Any) -> SpeedMode:
    if value not in SPEED_MODES:
        raise ValueError(f"snapshot: {value!r} is not a speed mode ({', '.join(SPEED_MODES)})")
    return value  # type: ignore[no-any-return]


_TAKES: dict[type, Callable[[ObserverLogic, Any], list[Output]]] = {
    Wrench: ObserverLogic._wrench, TrajectoryProgress: ObserverLogic._progress,
    ControllerState: ObserverLogic._controller, Utterance: ObserverLogic._utterance}
