"""Abstract-state tracking from scripted inputs: which transitions the observer publishes, and when."""

from __future__ import annotations

from typing import Any

from radrv.runtime import keys
from radrv.runtime.config import ObserverSection, load_config
from radrv.runtime.conformance import ConformanceMonitor
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import ControllerState, TrajectoryProgress, Utterance, Vector3, Wrench
from radrv.services.observer.tracker import ObserverLogic

INSTANCE = instance_of(load_config())


class Script:
    """Drives an ObserverLogic with hand-written inputs on a shared clock; collects transitions.

    Starts with a second of plain drag force, so the observer has learnt the baseline.
    """

    def __init__(self, monitor: ConformanceMonitor | None = None) -> None:
        self.obs = ObserverLogic("r1", ObserverSection(), INSTANCE, monitor)
        self.outputs: list[Any] = []  # everything published, in order
        self.t = 0
        self.episode = 0
        self.segment = 0
        self.transitions: list[tuple[int, int]] = []
        self.causes: list[str] = []
        self.force(0.0, 1.0)

    def _feed(self, topic, msg) -> None:
        for top, out in self.obs.handle(topic, msg):
            self.outputs.append((top, out))
            if top == keys.TRANSITION:
                assert (out.src_name, out.dst_name) == (INSTANCE.names[out.src], INSTANCE.names[out.dst])
                self.transitions.append((out.src, out.dst))
                self.causes.append(out.cause)

    def force(self, excess: float, seconds: float) -> Script:
        for _ in range(round(seconds * 100)):
            self.t += 10_000_000
            mag = 8.0 + excess
            self._feed(keys.WRENCH, Wrench(robot="r1", stamp_ns=self.t, force=Vector3(0.0, 0.0, mag),
                                           torque=Vector3(0.0, 0.0, 0.0)))
        return self

    def segment_done(self, complete: bool = False) -> Script:
        self._feed(keys.TRAJECTORY, TrajectoryProgress(
            robot="r1", stamp_ns=self.t, episode=self.episode, segment=self.segment, segments=8,
            fraction=1.0, segment_done=True, complete=complete))
        self.segment += 1
        return self

    def mode(self, mode: str, attempt: int = 0, reactive: str = "", episode: int | None = None) -> Script:
        if episode is not None:
            self.episode = episode
            self.segment = 0
        self._feed(keys.CONTROLLER_STATE, ControllerState(
            robot="r1", stamp_ns=self.t, mode=mode, episode=self.episode, speed_scale=1.0, force_limit_n=30.0,
            attempt=attempt, reactive=reactive))
        return self

    def say(self, text: str, said_at_ns: int | None = None) -> Script:
        """An utterance, said now or (arriving late) at ``said_at_ns``."""
        stamp = self.t if said_at_ns is None else said_at_ns
        self._feed(keys.UTTERANCE, Utterance(robot="r1", stamp_ns=stamp, text=text))
        return self


def test_a_session_through_hri_to_completion_and_a_new_attempt() -> None:
    s = Script().mode("nominal").force(0, 1).segment_done()  # s0 -> s0
    s.force(6, 1).segment_done()  # suspected: s0 -> s1; its segment makes no second step
    s.force(6, 2).segment_done()  # monitoring: s1 -> s1
    s.force(13, 0.1).mode("mitigation")  # the controller stops first: s1 -> s4
    s.force(13, 1)  # the observer's own confirmation comes later and changes nothing
    s.mode("hri").force(13, 1).say("sorry, I can't reach it")  # s4 -> s5 -> s4
    s.mode("mitigation").mode("hri").force(13, 1).say("done, it's free now")  # s4 -> s5 -> s7
    s.force(0, 1).mode("nominal")  # resumed: s7 -> s0
    s.force(0, 1).segment_done(complete=True)  # s0 -> s0, s0 -> s3
    s.mode("home").mode("home").mode("nominal", episode=1)  # s3 -> s9, s9 -> s9, s9 -> s0
    assert s.transitions == [(0, 0), (0, 1), (1, 1), (1, 4), (4, 5), (5, 4), (4, 5), (5, 7), (7, 0),
                             (0, 0), (0, 3), (3, 9), (9, 9), (9, 0)]


def test_a_late_answer_to_the_previous_request_is_not_the_new_requests_outcome() -> None:
    """The chat is its own publisher: "I can't" may arrive after the controller has asked again.

    Taking it as the new request's answer counted one failure twice and, the observer then being in
    s4, lost the new request's success: P8 came out far above the truth.
    """
    s = Script().mode("nominal").force(6, 1).force(13, 1).mode("mitigation").mode("hri")  # s0 s1 s4 s5
    s.force(13, 2)
    said = s.t  # the user: "I can't"; the controller gives up waiting and asks again at once ...
    s.mode("mitigation").mode("hri")  # s5 -> s4 (no answer yet), s4 -> s5
    s.say("sorry, I can't reach it", said_at_ns=said)  # ... and only then the chat arrives: no step
    s.force(13, 1).say("done, it's free now")  # the answer to the new request: s5 -> s7
    assert s.transitions == [(0, 1), (1, 4), (4, 5), (5, 4), (4, 5), (5, 7)]
    assert s.causes[2:] == ["hri_requested", "no_answer", "hri_requested", "help_given"]


def test_autonomous_attempts_until_the_timeout_abort() -> None:
    s = Script().mode("nominal").force(6, 1).force(13, 1).mode("mitigation")  # s0 -> s1 -> s4 by force
    s.mode("autonomous").mode("autonomous", attempt=1).mode("autonomous", attempt=1)  # repeat: no step
    s.mode("autonomous", attempt=2).mode("autonomous", attempt=3).mode("abort").mode("home")
    assert s.transitions == [(0, 1), (1, 4), (4, 6), (6, 6), (6, 6), (6, 6), (6, 8), (8, 9)]
    assert s.causes[:2] == ["snag_suspected", "snag_detected"]


def test_autonomous_success_is_seen_in_the_force() -> None:
    s = Script().mode("nominal").force(6, 1).force(13, 1).mode("mitigation").mode("autonomous")
    s.force(0, 1)
    assert s.transitions[-1] == (6, 7) and s.causes[-1] == "force_cleared"
    s.mode("nominal")
    assert s.transitions[-1] == (7, 0)


def test_escalations_unnoticed_before() -> None:
    pain = Script().mode("nominal").say("ouch, that hurts").say("stop!").mode("abort", reactive="pain_abort")
    assert pain.transitions == [(0, 2), (2, 8)]
    # The controller's force limit acts before the filtered force reaches the hard limit.
    hard = Script().mode("nominal").force(6, 1).mode("abort", reactive="force_limit").force(40, 0.3)
    assert hard.transitions == [(0, 1), (1, 2), (2, 8)] and hard.causes[1] == "force_limit"
    # Seen by the observer first: the hard limit, without any suspicion before it.
    seen = Script().mode("nominal").force(40, 0.2)
    assert seen.transitions == [(0, 2)] and seen.causes == ["hard_limit"]


def test_a_commanded_abort_is_not_an_escalation() -> None:
    s = Script().mode("nominal").force(0, 1).mode("abort").mode("home")
    assert s.transitions == [(0, 8), (8, 9)] and s.causes[0] == "commanded_abort"


def test_discomfort_is_tagged_but_moves_nothing() -> None:
    s = Script().mode("nominal")
    out = s.obs.handle(keys.UTTERANCE, Utterance(robot="r1", stamp_ns=1, text="it's a bit too tight"))
    assert [(t, m.kind) for t, m in out] == [(keys.EVENT, "discomfort")]
    assert s.obs.tracker.state == 0


def modes(s: Script) -> list[tuple[int, int, str]]:
    return [(m.src, m.dst, m.mode) for top, m in s.outputs if top == keys.TRANSITION]


def test_each_step_is_credited_to_the_speed_its_source_state_was_entered_at() -> None:
    """The first controller state sets the speed the first segment began at; a later change of
    speed in the middle of a segment counts from the next step on (a segment's snag risk is the
    speed's it started at)."""
    s = Script().mode("nominal")
    s.force(0.0, 0.5).segment_done()  # s0 -> s0, begun at nominal
    s.mode("compliant").force(0.0, 0.5).segment_done()  # begun at nominal, compliant from mid-segment
    s.force(0.0, 0.5).segment_done()  # begun at compliant
    assert modes(s) == [(0, 0, "nominal"), (0, 0, "nominal"), (0, 0, "compliant")]
