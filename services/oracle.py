"""The clairvoyant baseline: the adapter's own rule applied to the hidden truth, and the timeline that
scores any policy against it.

``TruthVerifier`` stands in for estimator and verifier: it reads the simulated world's hidden truth
at each speed mode and publishes the verdicts there, each guard's confidence 1 or 0 (nothing is
uncertain). The adapter it feeds is the adaptive one, unchanged, so the ``oracle`` policy is the
same rule without uncertainty: the best any learner could do, and the reference for regret. Its
decision parameters (P5, P6) are the mitigation the truth favours, as the oracle would choose it.

``OracleTimeline`` rides along in any evaluated session: a second, silent oracle adapter (fed the
truth, and the same events and controller states as the real one) says at every moment which speed
the oracle would dress at, and the timeline integrates the dressing time by the mode the
controller was actually at and whether it was the oracle's. Evaluation only: it needs the world's
truth, which no deployed service has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgspec
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection
from radrv.runtime.messages import MITIGATIONS, SPEED_MODES, ControllerState, Message, SpeedMode, VerdictSet
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.adapter.policy import AdapterLogic
from radrv.services.adapter.rule import choose_mitigation, choose_mode, holds_now, judge
from radrv.services.controller.lowlevel import SimulatedController
from radrv.services.controller.scenario import Truth, model_params
from radrv.services.verifier.logic import Statistics, VerifierLogic


class TruthVerifier(Processor):
    """Processor: nothing in; the verdicts at the world's hidden truth out, whenever it changes."""

    name = "verifier"
    inputs: tuple[Topic, ...] = ()
    tick_period_s = 0.1

    def __init__(self, world: SimulatedController, logic: VerifierLogic, adapter: AdapterSection) -> None:
        self.world = world
        self.logic = logic
        self.adapter = adapter
        self.speeds: dict[SpeedMode, float] = {"nominal": adapter.nominal_speed,
                                               "compliant": adapter.compliant_speed}
        self._truth: tuple[Any, ...] | None = None
        self._seq = 0
        self._memo: dict[tuple[Any, ...], tuple[VerdictSet, SpeedMode]] = {}  # by the truth's values

    def tick(self, now_ns: int) -> list[Output]:
        truth = self.world.world.truth
        if msgspec.structs.astuple(truth) == self._truth:
            return []
        self._truth = msgspec.structs.astuple(truth)
        return [(keys.VERDICT, self.at(truth, now_ns)[0])]

    def at(self, truth: Truth, stamp_ns: int = 0) -> tuple[VerdictSet, SpeedMode]:
        """The verdicts at ``truth`` (stamped ``stamp_ns``) and the mode the rule picks there."""
        key = msgspec.structs.astuple(truth)
        cached = self._memo.get(key)
        if cached is None:
            verdicts = self._verdicts(truth)
            delta = self.adapter.delta
            judgements = [judge(m, verdicts.at(m), self.adapter.guard,
                                {n: holds_now(v, delta, None, False) for n, v in verdicts.at(m).items()})
                          for m in SPEED_MODES]
            cached = self._memo[key] = verdicts, choose_mode(judgements).mode
        verdicts, mode = cached
        return msgspec.structs.replace(verdicts, stamp_ns=stamp_ns), mode

    def _verdicts(self, truth: Truth) -> VerdictSet:
        exponent = self.world.scenario.speed_exponent
        points = {m: self.logic.point(model_params(truth, speed, exponent))
                  for m, speed in self.speeds.items()}
        hri, autonomous = self.logic.settings.decision
        favoured = self._favoured(next(iter(points.values())))
        decision = {hri: 0.0, autonomous: 0.0}  # abort at every snag
        if favoured != "abort":
            decision[hri if favoured == "hri" else autonomous] = 1.0 - self.logic.settings.min_abort
        points = {m: {**point, **decision} for m, point in points.items()}
        fast = self.logic.assess(self.world.robot, 0, self._seq, points, pending=False)
        self._seq += 1
        certain = {m: {v.name: float(bool(v.satisfied)) for v in fast.verdicts if v.mode == m and v.bound_op}
                   for m in points}
        floor = self.logic.settings.mitigation_floor
        what_if = {f"confidence_{o}": float(fast.what_if.get(f"mitigation_success_{o}", 0.0) >= floor)
                   for o in MITIGATIONS}
        return self.logic.with_confidence(fast, Statistics(certain, {}, what_if))

    def _favoured(self, point: dict[str, float]) -> str:
        """The mitigation the truth favours (the adapter's rule at certain what-if values)."""
        hri, autonomous = self.logic.settings.decision
        what_if = self.logic.what_if({**point, hri: 0.5, autonomous: 0.5 - self.logic.settings.min_abort})
        floor = self.logic.settings.mitigation_floor
        certain = {**what_if, **{
            f"confidence_{o}": float(what_if.get(f"mitigation_success_{o}", 0.0) >= floor)
            for o in MITIGATIONS}}
        choice = choose_mitigation(certain, self.adapter.delta, floor, self.adapter.default_mitigation, 0.0)
        return self.adapter.default_mitigation if choice is None else choice.action


@dataclass(frozen=True)
class ModeScore:
    """One session's dressing time against the oracle's."""

    dressing_s: float  # time dressing (the controller at nominal or compliant speed)
    compliant_s: float  # ... of it compliant
    agreeing_s: float  # ... of it at the mode the oracle would dress at then
    # from the first drift to the first dressing at its oracle mode (None: no drift)
    drift_lag_s: float | None
    drift_switched: bool  # that happened within the session (else the lag runs to its end)


class OracleTimeline(Processor):
    """Processor: TaggedEvent and ControllerState in, nothing out; ``score()`` at the end."""

    name = "oracle"
    inputs: tuple[Topic, ...] = (keys.EVENT, keys.CONTROLLER_STATE)
    tick_period_s = 0.1

    def __init__(self, truth: TruthVerifier, adapter: AdapterSection, drift_episode: int | None) -> None:
        self.truth = truth
        self.oracle = AdapterLogic(truth.world.robot, msgspec.structs.replace(adapter, policy="adaptive"))
        self.drift_episode = drift_episode
        self._truth: tuple[Any, ...] | None = None
        self._mode: SpeedMode | None = None  # the controller's dressing mode (None: not dressing)
        self._t = 0
        self.dressing_s = self.compliant_s = self.agreeing_s = 0.0
        self._switched_ns: int | None = None  # when it first dressed at the post-drift oracle mode

    def _oracle_mode(self) -> SpeedMode:
        standing = self.oracle.standing
        return "nominal" if standing is not None and standing.action == "continue" else "compliant"

    def _advance(self, now_ns: int) -> None:
        """The time since the last input, at the modes in force during it."""
        if self._mode is not None and now_ns > self._t:
            dt = (now_ns - self._t) / 1e9
            self.dressing_s += dt
            self.compliant_s += dt * (self._mode == "compliant")
            self.agreeing_s += dt * (self._mode == self._oracle_mode())
        self._t = max(self._t, now_ns)

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        self._advance(msg.stamp_ns)
        self._feed_truth(msg.stamp_ns)
        self.oracle.handle(topic, msg)
        if isinstance(msg, ControllerState):
            self._mode = msg.mode if msg.mode in SPEED_MODES else None  # type: ignore[assignment]
            self._watch_drift(msg.stamp_ns)
        return []

    def tick(self, now_ns: int) -> list[Output]:
        self._advance(now_ns)
        self.oracle.tick(now_ns)  # first: at the start it is up before any verdict, as the real adapter
        self._feed_truth(now_ns)
        return []

    def _feed_truth(self, now_ns: int) -> None:
        truth = self.truth.world.world.truth
        if msgspec.structs.astuple(truth) != self._truth:
            self._truth = msgspec.structs.astuple(truth)
            self.oracle.handle(keys.VERDICT, self.truth.at(truth, now_ns)[0])

    def _watch_drift(self, now_ns: int) -> None:
        world, episode = self.truth.world, self.drift_episode
        if episode is None or self._switched_ns is not None or world.episode < episode or self._mode is None:
            return
        if self._mode == self.truth.at(world.scenario.truth_at(episode))[1]:
            self._switched_ns = now_ns

    def score(self, end_ns: int) -> ModeScore:
        self._advance(end_ns)
        lag: float | None = None
        records = self.truth.world.records
        episode = self.drift_episode
        if episode is not None and len(records) > episode:
            start = records[episode].start_s
            end = self._switched_ns / 1e9 if self._switched_ns is not None else end_ns / 1e9
            lag = max(0.0, end - start)
        return ModeScore(self.dressing_s, self.compliant_s, self.agreeing_s, lag,
                         self._switched_ns is not None)

    def snapshot(self) -> dict[str, Any]:
        return {"dressing_s": self.dressing_s, "compliant_s": self.compliant_s, "agreeing_s": self.agreeing_s}
