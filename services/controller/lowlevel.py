"""The simulated low-level controller: executes the trajectory and the adapter's commands in the world.

Its reactive behaviours are the paper's and need no high level: a force over the limit stops the
robot, backs off and aborts; each report of discomfort or pain slows it down, enough of them (or
"stop") abort. A stale or missing command stream means compliant (slow, low force), never "carry on".
At a tightened snag it stops and waits ``decision_timeout_s`` for a mitigation command, then uses its
own default. Time is the virtual time of ``tick(now_ns)``: samples are generated at exact multiples of
the sample period, however coarse the ticks.

Published: a Wrench per sample; TrajectoryProgress at ``progress_rate_hz`` and at each segment end;
ControllerState on every change, and at home exactly one per home step (the model's s9 step);
Utterance whenever the simulated user speaks. ``attempt`` counts failed autonomous attempts.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import msgspec
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import ModelSection, SimulationSection
from radrv.runtime.messages import (
    Command,
    ControllerMode,
    ControllerState,
    Message,
    TrajectoryProgress,
    Utterance,
    Vector3,
    Wrench,
)
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.controller.scenario import Scenario, load_scenario, model_params
from radrv.services.controller.world import DressingWorld, SegmentPlan

ForceSink = Callable[[int, float, float, float], list[Output]]  # (stamp, force x, y, z): what it publishes
Hand = Callable[[list[Output]], list[Output]]  # messages to their subscribers: what they publish
Others = Callable[[int], float | None]  # the other processors ticked at a step: when next (None: published)
Phase = Literal["dressing", "mitigation", "hri", "autonomous", "freeing", "abort", "complete", "home"]
_DIRECTION = (0.36, 0.48, 0.8)  # unit vector the garment pulls along, in the sensor frame


@dataclass
class EpisodeRecord:
    """Ground truth of one dressing attempt, for evaluation only (never published)."""

    episode: int
    start_s: float
    end_s: float | None = None  # arrival at home
    outcome: str = ""  # "complete" or "abort"
    escalated: bool = False  # an escalation happened (unnoticed before, s0/s1 -> s2)
    snags: int = 0  # tightened snags the robot stopped at
    freed: int = 0  # ... of which mitigated (by the user or autonomously)
    hri_requests: int = 0
    autonomous_attempts: int = 0
    reactions: list[str] = field(default_factory=list)


class SimulatedController(Processor):
    """Processor: Command in; Wrench, TrajectoryProgress, ControllerState, Utterance out."""

    name = "controller"
    inputs: tuple[Topic, ...] = (keys.COMMAND,)
    watches = ("adapter",)

    def __init__(self, robot: str, config: SimulationSection, model: ModelSection,
                 scenario: Scenario | None = None, seed: int | None = None) -> None:
        self.robot = keys.check_robot_id(robot)
        self.cfg = config
        self.scenario = scenario if scenario is not None else load_scenario(config.scenario)
        if self.scenario.segments not in (None, model.trajectory_steps):
            raise RadrvError(f"scenario {self.scenario.name}: segments = {self.scenario.segments} disagrees "
                             f"with model.trajectory_steps = {model.trajectory_steps} (the model the "
                             "verifier checks); set [model] trajectory_steps, or drop segments")
        self.segments = model.trajectory_steps
        self.retry_budget = model.retry_budget
        rng = random.Random(config.seed if seed is None else seed)
        self.world = DressingWorld(self.scenario, config, rng)
        self.tick_period_s = 1.0 / config.force_rate_hz
        self.period_ns = 1e9 / config.force_rate_hz  # sample k is at the first tick's time + round(k * this)
        self._progress_ns = round(1.0 / config.progress_rate_hz * 1e9)
        self.records: list[EpisodeRecord] = []
        self.command: Command | None = None  # in force, within the envelope
        self._in_force: tuple[ControllerMode, float, float] | None = None  # its set point, while valid
        self._compliant: tuple[ControllerMode, float, float] = (
            "compliant", config.compliant_speed, config.compliant_force_limit_n)
        self.envelope = ""  # what of it was clamped
        self._expiry_ns = 0
        self._t0: int | None = None
        self._k = 0
        self.now_ns = 0
        self.phase: Phase = "dressing"
        self.episode = 0
        self.segment = 0
        self.fraction = 0.0
        self.caught = False
        self._plan: SegmentPlan | None = None
        self._plan_fired = False
        self._discomfort_fired = False
        self._free_mode: ControllerMode = "autonomous"  # mode shown while the force falls after a mitigation
        self._tighten_at: int | None = None
        self._deadline: int | None = None
        self._pending: list[tuple[int, str]] = []  # (time, what): scheduled user speech and answers
        self._pain_factor = 1.0
        self._pain_reports = 0
        self.reactive = ""
        self.attempt = 0
        self._snag_start: int | None = None
        self._next_progress = 0
        self._published: tuple[Any, ...] | None = None
        self._out: list[Output] = []

    # -- time ------------------------------------------------------------------------------------
    def tick(self, now_ns: int) -> list[Output]:
        self._out = []
        if self._t0 is None:
            self._t0 = self.now_ns = now_ns
            self._start_episode()
            self._sample(0.0)
        period = self.period_ns
        while (t := self._t0 + round((self._k + 1) * period)) <= now_ns:
            self._k += 1
            dt = (t - self.now_ns) / 1e9
            self.now_ns = t
            self._step(dt)
        return self._out

    @property
    def samples(self) -> int:
        """Index of the last force sample taken (0: the first tick's)."""
        return self._k

    def advance(self, until_ns: int, force: ForceSink, hand: Hand, others_due: float,
                others: Others) -> list[Output] | None:
        """The closed loop's fast path: the samples ``tick(until_ns)`` would take, for as long as each
        is plain, its force handed to ``force`` (the observer's, directly) instead of published;
        after a sample at or past ``others_due``, ``others(t)`` ticks the loop's other processors
        at its step and says when they are next due, or ``None`` if they published (then this stops).

        A sample is plain when nothing happens in it but the force and perhaps a report of progress:
        no speech or answer due, no deadline, no segment event, no snag held, the command in force
        not expiring. Then the state ``tick`` publishes after it is the one it published last
        (every other change of it comes with an event), so none is. A report goes to ``hand`` (its
        subscribers take it, what they publish comes back undelivered), before the force, as the
        bus would deliver them. Stops before the first sample that is not plain (``tick`` takes
        it), or after one with consequences: the abort's outputs if it was over the force limit,
        then what the report and the force made, returned for the bus to deliver."""
        if self._t0 is None:
            return None
        phase, plan, pending, expiry = self.phase, self._plan, self._pending, self._expiry_ns
        set_point = self._set_point()
        speed = set_point[1] * self._pain_factor
        limit = set_point[2] if phase in ("dressing", "complete") else math.inf
        baseline, segment_s = self.cfg.baseline_n, self.scenario.segment_s
        # the first time at which a sample is not plain for want of time: past ``until_ns``, a
        # speech or answer due, the deadline, the command expiring, the mitigation timing out
        stop: float = until_ns + 1
        if pending:
            stop = min(stop, *(p[0] for p in pending))
        if self._deadline is not None:
            stop = min(stop, self._deadline)
        if self.now_ns <= expiry:
            stop = min(stop, expiry + 1)
        if self._snag_start is not None and phase in ("mitigation", "hri", "autonomous"):
            stop = min(stop, self._snag_start + math.floor(self.cfg.max_mitigation_s * 1e9) + 1)
        dressing = phase == "dressing"
        cap = progress = math.inf
        if dressing:
            assert plan is not None
            if self._tighten_at is not None or self.records[-1].escalated:
                return None  # a held garment: ``_dress`` it is
            cap = 1.0 if self._plan_fired else min(1.0, plan.at_fraction)  # a segment event
            if plan.discomfort_at is not None and not self._discomfort_fired:
                cap = min(cap, plan.discomfort_at)
            progress = self._next_progress
        dx, dy, dz = _DIRECTION
        step, period, t0 = self.world.step, self.period_ns, self._t0
        whole = int(period) if period.is_integer() else 0  # then sample k + 1 is sample k's time + it
        k, now, fraction = self._k, self.now_ns, self.fraction
        gap, dt, moves = -1, 0.0, 0.0  # the last step (ns), in seconds, and the fraction it moves
        out: list[Output] | None = None
        while (t := now + whole if whole else t0 + round((k + 1) * period)) < stop:
            if t - now != gap:  # the same every sample, or one of two
                gap = t - now
                dt = gap / 1e9
                moves = dt * speed / segment_s
            if dressing:
                moved = fraction + moves
                if moved >= cap:
                    break
                fraction = moved
            k, now = k + 1, t
            made = None
            if t >= progress:  # published before the force: its subscribers take it first
                self._k, self.now_ns, self.fraction = k, now, fraction
                self._out = []
                self._progress()
                made = hand(self._out)
                progress = self._next_progress
            magnitude = step(dt)
            out = force(t, magnitude * dx, magnitude * dy, magnitude * dz)
            if magnitude - baseline > limit:
                self._k, self.now_ns, self.fraction = k, now, fraction
                self._out = []
                self._abort("force_limit")
                return [*self._out, *(made or ()), *out]
            if made or out:
                out = [*(made or ()), *out]
                break
            out = None
            if t + 0.5 >= others_due:  # the others' ticks at this step, in the state it left
                self._k, self.now_ns, self.fraction = k, now, fraction
                due = others(t)
                if due is None:  # they published: what it did to this state is for the next call
                    return None
                others_due = due
        self._k, self.now_ns, self.fraction = k, now, fraction
        return out

    def _at(self, delay_s: float) -> int:
        return self.now_ns + round(delay_s * 1e9)

    def _step(self, dt: float) -> None:
        if self._pending:
            for item in [p for p in self._pending if p[0] <= self.now_ns]:
                self._pending.remove(item)
                self._on_pending(item[1])
        due = self._deadline is not None and self.now_ns >= self._deadline
        if self.phase == "dressing":
            self._dress(dt)
        elif due:
            self._deadline = None
            self._on_deadline()
        if self.phase in ("mitigation", "hri", "autonomous") and self._snag_start is not None and \
                self.now_ns - self._snag_start > self.cfg.max_mitigation_s * 1e9:
            self._abort("mitigation_timeout")
        self._sample(dt)

    # -- dressing --------------------------------------------------------------------------------
    def _set_point(self) -> tuple[ControllerMode, float, float]:
        """(mode label, speed scale, force limit) from the command in force, or compliant if stale.
        Asked several times a sample, it changes only with a command and when that expires: kept
        in ``_in_force`` until then (a new command or a lost adapter clears it)."""
        if self._in_force is not None and self.now_ns <= self._expiry_ns:
            return self._in_force
        cmd = self.command
        if cmd is None or self.now_ns > self._expiry_ns:
            return self._compliant
        nominal = cmd.action != "compliant" and cmd.speed_scale >= 1
        self._in_force = ("nominal" if nominal else "compliant"), cmd.speed_scale, cmd.force_limit_n
        return self._in_force

    def _stopped(self) -> bool:
        """A valid ``abort`` in force: the adapter holds the robot at home (a controlled stop)."""
        return self.command is not None and self.command.action == "abort" and self.now_ns <= self._expiry_ns

    def _speed(self) -> float:
        return self._set_point()[1] * self._pain_factor

    def _start_episode(self) -> None:
        self.world.begin_episode(self.episode)
        self.records.append(EpisodeRecord(self.episode, self.now_ns / 1e9))
        self.phase = "dressing"
        self.segment = 0
        self._pain_factor = 1.0
        self._pain_reports = 0
        self.reactive = ""
        self._start_segment()
        self._publish_state(force=True)

    def _start_segment(self) -> None:
        self.fraction = 0.0
        self._plan = self.world.plan_segment(self.caught, self._speed())
        self._plan_fired = False
        self._discomfort_fired = False
        self._next_progress = self.now_ns

    def _dress(self, dt: float) -> None:
        plan = self._plan
        assert plan is not None
        self.fraction += dt * self._speed() / self.scenario.segment_s
        if self._tighten_at is not None or self.records[-1].escalated:
            # a tightened or escalating snag holds the garment: the segment does not end
            self.fraction = min(self.fraction, 0.999)
            if self._tighten_at is not None and self.now_ns >= self._tighten_at:
                self._tighten_at = None
                self._enter_mitigation()
                return
        if not self._plan_fired and self.fraction >= plan.at_fraction:
            self._plan_fired = True
            self._fire(plan)
        if plan.discomfort_at is not None and not self._discomfort_fired and \
                self.fraction >= plan.discomfort_at:
            self._discomfort_fired = True
            self._speak("discomfort")
        if self.phase != "dressing":
            return
        if self.fraction >= 1.0:
            last = self.segment + 1 >= self.segments
            self._progress(segment_done=True, complete=last)
            if last:
                self._complete()
            else:
                self.segment += 1
                self._start_segment()
        elif self.now_ns >= self._next_progress:
            self._progress()

    def _fire(self, plan: SegmentPlan) -> None:
        cfg, world = self.cfg, self.world
        if plan.kind == "catch":
            self.caught = True
            world.ramp(cfg.band_n, cfg.ramp_s)
        elif plan.kind == "tighten":
            world.ramp(cfg.confirm_n, cfg.ramp_s)
            self._tighten_at = self._at(cfg.ramp_s)
        elif plan.kind == "escalate":
            self.records[-1].escalated = True
            if plan.by_pain:
                self._speak("pain")
                self._pending.append((self._at(cfg.pain_repeat_s), "stop"))
            else:
                world.ramp(cfg.escalation_n, cfg.spike_s)

    def _progress(self, segment_done: bool = False, complete: bool = False) -> None:
        self._next_progress = self.now_ns + self._progress_ns
        self._out.append((keys.TRAJECTORY, TrajectoryProgress(
            robot=self.robot, stamp_ns=self.now_ns, episode=self.episode, segment=self.segment,
            segments=self.segments, fraction=min(self.fraction, 1.0), segment_done=segment_done,
            complete=complete)))

    # -- the user --------------------------------------------------------------------------------
    def _speak(self, intent: str) -> None:
        said = self.world.say(intent)
        self._out.append((keys.UTTERANCE, Utterance(robot=self.robot, stamp_ns=self.now_ns, text=said.text,
                                                    intent=said.intent, entities=said.entities)))
        if intent in ("pain", "discomfort"):
            self._pain_reports += 1
            self._pain_factor *= self.cfg.pain_slowdown
            self._react("pain_slowdown")
            if self._pain_reports >= self.cfg.pain_abort_reports:
                self._abort("pain_abort" if intent == "pain" else "discomfort_abort")
        elif intent == "stop":
            self._abort("pain_abort")

    def _react(self, what: str) -> None:
        self.reactive = what
        self.records[-1].reactions.append(what)

    def _on_pending(self, what: str) -> None:
        if what == "stop":
            if self.phase in ("dressing", "complete"):
                self._speak("stop")
        elif self.phase == "hri":
            if what == "help_given":
                self._speak("help_given")
                self._free()
            else:
                if what == "cannot_help":
                    self._speak("cannot_help")
                self._enter_mitigation()

    # -- mitigation ------------------------------------------------------------------------------
    def _enter_mitigation(self) -> None:
        if self._snag_start is None:
            self._snag_start = self.now_ns
            self.records[-1].snags += 1
        self.phase = "mitigation"
        self._deadline = self._at(self.cfg.decision_timeout_s)
        self._pending = [p for p in self._pending if p[1] == "stop"]
        self._publish_state()

    def _start_mitigation(self, how: str) -> None:
        rec = self.records[-1]
        if how == "hri":
            self.phase = "hri"
            rec.hri_requests += 1
            answer = self.world.hri_answer()
            self._deadline = None
            self._pending.append((self._at(answer.delay_s), answer.kind))
        else:
            self.phase = "autonomous"
            rec.autonomous_attempts += 1
            self._deadline = self._at(self.cfg.attempt_s)
        self._publish_state()

    def _free(self) -> None:
        self.records[-1].freed += 1
        self.world.ramp(0.0, self.cfg.release_s)
        self._free_mode = self._mode()
        self.phase = "freeing"
        self._deadline = self._at(2 * self.cfg.release_s + 0.3)

    def _on_deadline(self) -> None:
        if self.phase == "mitigation":
            self._start_mitigation(self.cfg.default_mitigation)
        elif self.phase == "autonomous":
            if self.world.attempt_succeeds():
                self._free()
                return
            self.attempt += 1
            self._publish_state()
            if self.attempt >= self.retry_budget:
                self._abort("")
            else:
                self.records[-1].autonomous_attempts += 1
                self._deadline = self._at(self.cfg.attempt_s)
        elif self.phase == "freeing":
            self.caught = False
            self.attempt = 0
            self._snag_start = None
            self.phase = "dressing"
            self._start_segment()  # the interrupted segment is done again
            self._publish_state()
        elif self.phase in ("abort", "complete"):
            self._go_home()
        elif self.phase == "home":
            if self._stopped():
                self._deadline = self._at(self.cfg.home_step_s)  # held: no model step, no new attempt
            elif self.world.stays_home():
                self._deadline = self._at(self.cfg.home_step_s)
                self._publish_state(force=True)
            else:
                self.episode += 1
                self._start_episode()

    def _abort(self, reaction: str) -> None:
        if reaction:
            self._react(reaction)
        self.records[-1].outcome = "abort"
        self.phase = "abort"
        self._tighten_at = None
        self._pending = []
        self.world.ramp(0.0, self.cfg.abort_backoff_s / 2)
        self._deadline = self._at(self.cfg.abort_backoff_s)
        self._publish_state()

    def _complete(self) -> None:
        self.records[-1].outcome = "complete"
        self.phase = "complete"
        self.caught = False
        self.world.ramp(0.0, self.cfg.release_s)
        self._deadline = self._at(self.cfg.complete_s)

    def _go_home(self) -> None:
        self.records[-1].end_s = self.now_ns / 1e9
        self.phase = "home"
        self.caught = False
        self.attempt = 0
        self._snag_start = None
        self._pending = []
        self._deadline = self._at(self.cfg.home_step_s)
        self._publish_state(force=True)

    # -- sensing and state -----------------------------------------------------------------------
    def _sample(self, dt: float) -> None:
        magnitude = self.world.step(dt)
        dx, dy, dz = _DIRECTION
        self._out.append((keys.WRENCH, Wrench(
            robot=self.robot, stamp_ns=self.now_ns, frame_id="ft_sensor",
            force=Vector3(magnitude * dx, magnitude * dy, magnitude * dz),
            torque=Vector3(0.02 * magnitude * dy, -0.02 * magnitude * dx, 0.0))))
        if self.phase in ("dressing", "complete") and magnitude - self.cfg.baseline_n > self._set_point()[2]:
            self._abort("force_limit")
            return
        self._publish_state()

    def _mode(self) -> ControllerMode:
        if self.phase in ("dressing", "complete"):
            return self._set_point()[0]
        if self.phase == "freeing":
            return self._free_mode
        return self.phase

    def _publish_state(self, force: bool = False) -> None:
        if self._t0 is None:  # no time before the first tick: the first tick says the state
            return
        mode = self._mode()
        phase, set_point = self.phase, self._set_point()
        limit = set_point[2] if phase != "home" else self.cfg.compliant_force_limit_n
        speed = round(set_point[1] * self._pain_factor, 6) if phase == "dressing" else 0.0
        seq = self.command.seq if self.command is not None and self.now_ns <= self._expiry_ns else -1
        envelope = self.envelope if seq >= 0 else ""
        key = (mode, self.episode, self.attempt, self.reactive, speed, limit, envelope)
        if not force and key == self._published:
            return
        self._published = key
        self._out.append((keys.CONTROLLER_STATE, ControllerState(
            robot=self.robot, stamp_ns=self.now_ns, mode=mode, episode=self.episode, speed_scale=speed,
            force_limit_n=limit, attempt=self.attempt, reactive=self.reactive, command_seq=seq,
            envelope=envelope)))

    # -- commands --------------------------------------------------------------------------------
    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        if not isinstance(msg, Command):
            raise ValueError(f"controller: unexpected message on {'/'.join(topic)}")
        self._out = []
        self.command, self.envelope = self._within_envelope(msg)
        self._in_force = None
        self._expiry_ns = self.now_ns + round(self.command.valid_for_s * 1e9)  # own clock, from arrival
        if msg.action == "abort" and self.phase in ("dressing", "mitigation", "hri", "autonomous"):
            self._abort("")
        elif msg.action in ("hri", "autonomous") and self.phase == "mitigation":
            self._start_mitigation(msg.action)
        else:
            self._publish_state()
        return self._out

    def _within_envelope(self, msg: Command) -> tuple[Command, str]:
        """The command clamped to the controller's own limits, and what was clamped ("" if nothing):
        no command, whoever sent it, takes the robot faster, harder or longer than configured."""
        cfg = self.cfg
        if msg.speed_scale <= cfg.max_speed_scale and msg.force_limit_n <= cfg.nominal_force_limit_n and \
                msg.valid_for_s <= cfg.max_command_valid_s:
            return msg, ""  # within them, as nearly every command is
        limits = {"speed_scale": cfg.max_speed_scale, "force_limit_n": cfg.nominal_force_limit_n,
                  "valid_for_s": cfg.max_command_valid_s}
        over = {name: limit for name, limit in limits.items() if getattr(msg, name) > limit}
        if not over:
            return msg, ""
        note = ", ".join(f"{name} {getattr(msg, name):.4g} > {limit:g}" for name, limit in over.items())
        return msgspec.structs.replace(msg, **over), f"clamped: {note}"

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        """A lost adapter is a silent one: the command in force expires now (compliant)."""
        if alive:
            return []
        self._out = []
        self._expiry_ns = min(self._expiry_ns, self.now_ns - 1)
        self._in_force = None
        self._publish_state()
        return self._out

    # -- inspection ------------------------------------------------------------------------------
    def truth(self, speed: float = 1.0) -> dict[str, float]:
        """The model parameters the hidden truth of the current episode induces (for demo and tests)."""
        return model_params(self.world.truth, speed, self.scenario.speed_exponent)

    def snapshot(self) -> dict[str, Any]:
        return {"phase": self.phase, "mode": self._mode(), "episode": self.episode, "segment": self.segment,
                "fraction": self.fraction, "excess_n": self.world.excess, "attempt": self.attempt,
                "reactive": self.reactive, "scenario": self.scenario.name, "truth": self.truth(),
                "episodes": [asdict(r) for r in self.records]}
