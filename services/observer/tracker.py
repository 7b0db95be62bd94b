"""The observer: tags raw inputs and tracks the paper's abstract state s0..s9 from them.

Every tagged event is published as a TaggedEvent; every abstract transition the events make
observable as a Transition (self-loops included: a segment done with no snag is s0 -> s0). The
observer sees what a real one would: force samples, trajectory progress, the controller's published
state and the chat; never the simulator's ground truth.

Transitions and what makes them observable:
  s0 -> s0 segment done with no event | s0 -> s1 snag suspected | s0 -> s2 escalation
  s1 -> s1 segment done under monitoring | s1 -> s4 snag confirmed (force, or controller stops)
  s1 -> s2 escalation | s0/s1 -> s3 trajectory complete
     (an escalation is what the sensing missed and the user or the limits end: the hard force limit,
     "stop", or the controller's abort on repeated reports of pain or discomfort; a report of pain
     alone is an event, as the paper's low level only slows down on it, and the task goes on)
  s4 -> s5/s6/s8 controller starts HRI / autonomous recovery / aborts
  s5 -> s7 user freed it (chat or force) | s5 -> s4 user cannot help, or no answer (controller waits)
     (an answer counts only if stamped after the request: the chat is its own publisher and arrives
     late, so "I can't" to one request may come after the controller has asked again)
  s6 -> s7 force back to baseline | s6 -> s6 a further attempt | s6 -> s8 abort
  s7 -> s0 dressing resumes | s2, s8 -> ..., s3 -> s9, s8 -> s9 the robot moves home
  s9 -> s9 one model step at home | s9 -> s0 a new dressing attempt starts
The observer publishes what it sees, also steps the model cannot make (an abort commanded during
dressing, s0/s1 -> s8; the controller's own abort of a snag not freed in time, s5 -> s8; autonomous
recovery started while the user is asked, s5 -> s6; a trajectory completed at a snag): with a
conformance monitor (``radrv.runtime.conformance``) each transition says whether the verified model
can make it, and each one it cannot is also published on ``observer/conformance``.
"""

from __future__ import annotations

import math
from typing import Any

from radrv.runtime import keys
from radrv.runtime.config import ObserverSection
from radrv.runtime.conformance import ConformanceMonitor
from radrv.runtime.messages import (
    Conformance,
    ControllerState,
    Message,
    TaggedEvent,
    TrajectoryProgress,
    Transition,
    Utterance,
    Wrench,
)
from radrv.runtime.pdtmc_map import STATE_NAMES
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.observer.tagging import ForceTagger, classify

DRESSING = (0, 1)
SNAG = (4, 5, 6)  # a confirmed snag: the mitigation decision, HRI, autonomous recovery
_ESCALATING_REACTIONS = ("force_limit", "pain_abort", "discomfort_abort")


class AbstractStateTracker:
    """The abstract state and the bookkeeping that turns events into exactly one step per segment."""

    def __init__(self) -> None:
        self.state = 0
        self.seq = 0
        self.episode: int | None = None
        self.segment_stepped = False  # this segment already made its s0/s1 step
        self.attempt = 0  # last autonomous attempt number seen in s6
        self.mode = ""
        self.entered_ns = 0  # stamp of the transition into the current state

    def go(self, dst: int, stamp_ns: int, cause: str, robot: str, conforms: bool = True) -> Transition:
        src = self.state
        self.state = dst
        self.entered_ns = stamp_ns
        if src in DRESSING:
            self.segment_stepped = True
        if dst == 0 and src != 0:
            self.segment_stepped = False
        msg = Transition(robot=robot, stamp_ns=stamp_ns, seq=self.seq, src=src, dst=dst,
                         src_name=STATE_NAMES[src], dst_name=STATE_NAMES[dst], cause=cause, conforms=conforms)
        self.seq += 1
        return msg


class ObserverLogic(Processor):
    """Processor: Wrench, TrajectoryProgress, ControllerState, Utterance in; TaggedEvent, Transition out."""

    name = "observer"
    inputs: tuple[Topic, ...] = (keys.WRENCH, keys.TRAJECTORY, keys.CONTROLLER_STATE, keys.UTTERANCE)

    def __init__(self, robot: str, config: ObserverSection,
                 monitor: ConformanceMonitor | None = None) -> None:
        self.robot = keys.check_robot_id(robot)
        self.config = config
        self.force = ForceTagger(config)
        self.tracker = AbstractStateTracker()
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

    def _escalate(self, stamp_ns: int, cause: str) -> list[Output]:
        if self.tracker.state not in DRESSING:
            return []
        return [self._event(stamp_ns, "escalation", "force" if cause == "hard_limit" else "chat",
                            detail=cause), *self._go(2, stamp_ns, cause)]

    # -- inputs --------------------------------------------------------------------------------
    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        if isinstance(msg, Wrench):
            return self._wrench(msg)
        if isinstance(msg, TrajectoryProgress):
            return self._progress(msg)
        if isinstance(msg, ControllerState):
            return self._controller(msg)
        if isinstance(msg, Utterance):
            return self._utterance(msg)
        raise ValueError(f"observer: unexpected message on {'/'.join(topic)}")

    def _wrench(self, msg: Wrench) -> list[Output]:
        f = msg.force
        magnitude = math.sqrt(f.x * f.x + f.y * f.y + f.z * f.z)
        if not math.isfinite(magnitude):
            raise ValueError("force: components must be finite")
        out: list[Output] = []
        state = self.tracker.state
        for ev in self.force.update(msg.stamp_ns, magnitude):
            out.append(self._event(msg.stamp_ns, ev.kind, "force", ev.excess_n))
            state = self.tracker.state
            if ev.kind == "snag_suspected" and state == 0:
                out.extend(self._go(1, msg.stamp_ns, "snag_suspected"))
            elif ev.kind == "snag_detected" and state == 1:
                out.extend(self._go(4, msg.stamp_ns, "snag_detected"))
            elif ev.kind == "hard_limit":
                out.extend(self._escalate(msg.stamp_ns, "hard_limit"))
            elif ev.kind == "snag_cleared" and state in (5, 6):
                out.extend(self._go(7, msg.stamp_ns, "force_cleared"))
        return out

    def _progress(self, msg: TrajectoryProgress) -> list[Output]:
        out: list[Output] = []
        tr = self.tracker
        if msg.segment_done:
            out.append(self._event(msg.stamp_ns, "segment_done", "trajectory", float(msg.segment)))
            if tr.state in DRESSING and not tr.segment_stepped:
                out.extend(self._go(tr.state, msg.stamp_ns, "segment_done"))
            tr.segment_stepped = False
        if msg.complete and tr.state in (*DRESSING, *SNAG):  # at a snag: a step the model cannot make
            out.append(self._event(msg.stamp_ns, "trajectory_complete", "trajectory"))
            out.extend(self._go(3, msg.stamp_ns, "trajectory_complete"))
        return out

    def _utterance(self, msg: Utterance) -> list[Output]:
        intent = classify(msg, self.config.intent_confidence)
        out = [self._event(msg.stamp_ns, intent.name, "chat", intent.confidence, msg.text)]
        # An answer said no later than the current request answered an earlier one, already counted.
        answers = self.tracker.state == 5 and msg.stamp_ns > self.tracker.entered_ns
        if intent.name == "stop":
            out.extend(self._escalate(msg.stamp_ns, intent.name))
        elif intent.name == "help_given" and answers:
            out.extend(self._go(7, msg.stamp_ns, "help_given"))
        elif intent.name == "cannot_help" and answers:
            out.extend(self._go(4, msg.stamp_ns, "cannot_help"))
        return out

    def _controller(self, msg: ControllerState) -> list[Output]:
        tr = self.tracker
        out: list[Output] = []
        if msg.mode != tr.mode:
            out.append(self._event(msg.stamp_ns, f"mode_{msg.mode}", "controller", msg.speed_scale,
                                   msg.reactive))
        new_episode = tr.episode is not None and msg.episode > tr.episode
        tr.episode = msg.episode
        tr.mode = msg.mode
        go = self._go
        s, t, mode = tr.state, msg.stamp_ns, msg.mode
        if mode == "abort":
            if s in DRESSING and msg.reactive in _ESCALATING_REACTIONS:
                out.extend(self._escalate(t, msg.reactive))
                s = tr.state
            if s != 8 and s not in (3, 7, 9):
                out.extend(go(8, t, "commanded_abort" if s in DRESSING else "abort"))
        elif mode == "home":
            if s in (3, 8, 9):
                out.extend(go(9, t, "at_home"))
        elif mode == "mitigation":
            if s == 0:
                out.extend(go(1, t, "controller_stopped"))
                s = 1
            if s in (1, 5):
                out.extend(go(4, t, "controller_stopped" if s == 1 else "no_answer"))
        elif mode == "hri" and s == 4:
            out.extend(go(5, t, "hri_requested"))
        elif mode == "autonomous":
            if s in (4, 5):  # from s5 (the user still asked) a step the model cannot make
                tr.attempt = msg.attempt
                out.extend(go(6, t, "autonomous_started"))
            elif s == 6 and msg.attempt > tr.attempt:
                tr.attempt = msg.attempt
                out.extend(go(6, t, "attempt_failed"))
        elif mode in ("nominal", "compliant"):
            if s in (5, 6):
                out.extend(go(7, t, "resumed"))
                s = 7
            if s == 7:
                out.extend(go(0, t, "resumed"))
            elif s == 9 and new_episode:
                out.extend(go(0, t, "new_episode"))
        return out

    def snapshot(self) -> dict[str, Any]:
        tr = self.tracker
        return {"state": tr.state, "state_name": STATE_NAMES[tr.state], "episode": tr.episode,
                "transitions": tr.seq, "events": self.events, "excess_n": self.force.excess,
                "baseline_n": self.force.baseline, "controller_mode": tr.mode,
                "nonconforming": self.monitor.violations if self.monitor is not None else None}
