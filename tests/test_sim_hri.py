"""P8 (the user could not help) learnt in the closed loop while the chat reaches the observer late.

A real chat is its own publisher behind speech recognition and NLU: the user's "I can't" arrives after
the controller has already stopped waiting and, at once on the adapter's command, asked again. The
observer must still see one outcome per request, so the estimate converges to the world's truth.
"""

from __future__ import annotations

import math
from typing import Any

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import SPEED_MODES, Message, Transition, Utterance
from radrv.runtime.processor import LocalBus, Output, Processor, Topic
from radrv.services.controller.scenario import load_scenario
from radrv.services.controller.world import HriAnswer
from radrv.services.estimator.bayes import EstimatorLogic
from radrv.services.observer.tracker import ObserverLogic
from radrv.services.pipeline import Options, Pipeline

CHAT_LATENCY_NS = 250_000_000
RATE_HZ = 50.0
SIMULATED_S = 3000
C0 = 1.0
Z = 3.5  # binomial standard errors allowed: a false alarm has probability < 0.05 %


class LateChat(Processor):
    """The observer with every utterance delivered CHAT_LATENCY_NS after it was said, in order."""

    def __init__(self, inner: ObserverLogic) -> None:
        self.inner = inner
        self.name = inner.name
        self.inputs = inner.inputs
        self.held: list[tuple[Topic, Utterance]] = []

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        if isinstance(msg, Utterance):
            self.held.append((topic, msg))
            return []
        return self.inner.handle(topic, msg)

    def tick(self, now_ns: int) -> list[Output]:
        out: list[Output] = []
        while self.held and self.held[0][1].stamp_ns + CHAT_LATENCY_NS <= now_ns:
            out += self.inner.handle(*self.held.pop(0))
        return out

    def snapshot(self) -> dict[str, Any]:
        return self.inner.snapshot()


@pytest.fixture(scope="module")
def run() -> tuple[float, list[HriAnswer], list[Transition], EstimatorLogic]:
    base = load_scenario("snag_prone")
    # A snag at every other segment whatever the speed, so a short run asks the user often; the
    # user's behaviour is snag_prone's.
    truth = msgspec.structs.replace(base.truth, snag=1.0, detectable=1.0, monitor_stay=0.0, confirm=1.0)
    scenario = msgspec.structs.replace(base, truth=truth, speed_exponent=0.0, drift=[])
    cfg = load_config()
    cfg = msgspec.structs.replace(
        cfg, estimator=msgspec.structs.replace(cfg.estimator, alpha=1.0, c0=C0, state_c0={}),
        # Without a verifier the adapter asks the user at every stop, and again at once after a failure.
        adapter=msgspec.structs.replace(cfg.adapter, default_mitigation="hri"))
    pipeline = Pipeline(cfg, Options(scenario=scenario, seed=5, rate_hz=RATE_HZ))
    ctl = pipeline.controller("r1")
    answers: list[HriAnswer] = []
    draw = ctl.world.hri_answer

    def recorded() -> HriAnswer:
        answers.append(draw())
        return answers[-1]

    ctl.world.hri_answer = recorded  # type: ignore[method-assign]
    est = pipeline.estimator("r1")
    bus = LocalBus([ctl, LateChat(pipeline.observer("r1")), est, pipeline.adapter("r1")], record=True)
    period_ns = round(1e9 / RATE_HZ)
    for k in range(round(SIMULATED_S * RATE_HZ) + 1):
        bus.tick(k * period_ns)
    outcomes = [m for t, m in bus.log if t == keys.TRANSITION and m.src == 5]
    return 1 - truth.hri_success, answers, outcomes, est


def test_each_request_has_the_outcome_the_world_drew(run) -> None:
    _, answers, outcomes, _ = run
    assert len(answers) >= 300
    assert len(answers) - len(outcomes) in (0, 1)  # the last request may still be open
    expected = [7 if a.kind == "help_given" else 4 for a in answers[:len(outcomes)]]
    assert [m.dst for m in outcomes] == expected
    # The race was run: every "I can't" reached the observer after the controller had asked again.
    assert sum(a.kind == "cannot_help" for a in answers) >= 20


def test_p8_estimate_within_binomial_tolerance_of_the_truth(run) -> None:
    p, _, outcomes, est = run
    k = est.beliefs["nominal"][5].count  # s5 is learnt at every speed alike: one belief
    assert k == len(outcomes)
    # estimate = c0/(c0+k) p0 + k/(c0+k) f, with f the observed share of failures: the prior's pull
    # plus Z standard errors of f around p bound its distance to p.
    p0 = load_config().estimator.priors["P8"]
    tolerance = C0 / (C0 + k) * abs(p0 - p) + k / (C0 + k) * Z * math.sqrt(p * (1 - p) / k)
    for mode in SPEED_MODES:
        got = est.params(mode)["P8"]
        assert abs(got - p) <= tolerance, (mode, got, p, tolerance, k)
