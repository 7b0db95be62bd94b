"""Controller + world -> observer -> estimator in the loop: what the observer sees matches the hidden
truth, and the estimates converge to the scenario's parameters."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import Config, load_config
from radrv.runtime.messages import Command, ControllerState, Message
from radrv.runtime.processor import LocalBus, Output, Processor
from radrv.services.controller.lowlevel import SimulatedController
from radrv.services.controller.scenario import Scenario, load_scenario
from radrv.services.estimator.bayes import EstimatorLogic
from radrv.services.pipeline import Options, Pipeline

# The model's edges (Appendix A), plus s5 -> s8: the controller's own abort of a snag not freed in time.
EDGES = {0: {0, 1, 2, 3}, 1: {1, 2, 3, 4}, 2: {8}, 3: {9}, 4: {5, 6, 8}, 5: {4, 7, 8}, 6: {6, 7, 8},
         7: {0}, 8: {9}, 9: {0, 9}}


class Alternating(Processor):
    """A stand-in adapter: always continue at nominal speed, HRI and autonomous recovery by turns."""

    name = "test-adapter"
    inputs = (keys.CONTROLLER_STATE,)
    tick_period_s = 0.1  # as the adapter's

    def __init__(self) -> None:
        self.seq = 0
        self.last = -(10**18)
        self.turn = 0

    def _cmd(self, action: Any, now: int) -> list[Output]:
        self.seq += 1
        self.last = now
        return [(keys.COMMAND, Command(robot="r1", stamp_ns=now, seq=self.seq, action=action, speed_scale=1.0,
                                       force_limit_n=30.0, valid_for_s=1.0, reason="test"))]

    def handle(self, topic: Any, msg: Message) -> list[Output]:
        if isinstance(msg, ControllerState) and msg.mode == "mitigation":
            self.turn += 1
            return self._cmd("hri" if self.turn % 2 else "autonomous", msg.stamp_ns)
        return []

    def tick(self, now_ns: int) -> list[Output]:
        return self._cmd("continue", now_ns) if now_ns - self.last >= 400_000_000 else []


def with_estimator(**fields: Any) -> Config:
    """The shipped configuration with other estimator settings (one prior weight ``c0`` for every
    state unless ``state_c0`` is given)."""
    cfg = load_config()
    fields = {"state_c0": {}, **fields}
    return msgspec.structs.replace(cfg, estimator=msgspec.structs.replace(cfg.estimator, **fields))


def built(cfg: Config, scenario: Scenario, seed: int) -> Pipeline:
    """The pipeline's builders at 50 Hz force samples, on ``scenario``."""
    return Pipeline(cfg, Options(scenario=scenario, seed=seed, rate_hz=50.0))


@pytest.fixture(scope="module")
def session() -> tuple[SimulatedController, EstimatorLogic, list[Output]]:
    pipeline = built(with_estimator(alpha=1.0, c0=1.0), msgspec.structs.replace(load_scenario("snag_prone"),
                                                                                 drift=[]), seed=21)
    ctl, est = pipeline.controller("r1"), pipeline.estimator("r1")
    bus = LocalBus([Alternating(), ctl, pipeline.observer("r1"), est], record=True)
    for k in range(50 * 3000 + 1):  # 3000 simulated seconds
        bus.tick(k * 20_000_000)
    return ctl, est, bus.log


def test_every_observed_transition_is_an_edge_of_the_model(session) -> None:
    _, _, log = session
    steps = [(m.src, m.dst) for t, m in log if t == keys.TRANSITION]
    assert len(steps) > 1000
    assert all(dst in EDGES[src] for src, dst in steps), Counter(s for s in steps if s[1] not in EDGES[s[0]])
    assert [m.seq for t, m in log if t == keys.TRANSITION] == list(range(len(steps)))


def test_the_observer_sees_what_happened(session) -> None:
    ctl, _, log = session
    steps = Counter((m.src, m.dst) for t, m in log if t == keys.TRANSITION)
    done = [r for r in ctl.records if r.end_s is not None]
    finished_steps = Counter((m.src, m.dst) for t, m in log if t == keys.TRANSITION
                             and m.stamp_ns <= done[-1].end_s * 1e9)
    assert finished_steps[(0, 2)] + finished_steps[(1, 2)] == sum(r.escalated for r in done)
    assert finished_steps[(1, 4)] == sum(r.snags for r in done)
    assert finished_steps[(4, 5)] == sum(r.hri_requests for r in done)
    assert finished_steps[(8, 9)] == sum(r.outcome == "abort" for r in done)
    assert finished_steps[(3, 9)] == sum(r.outcome == "complete" for r in done)
    assert steps[(9, 0)] == len(ctl.records) - 1


def test_estimates_converge_to_the_hidden_truth(session) -> None:
    ctl, est, _ = session
    truth = ctl.truth()
    params = est.params("nominal")  # the stand-in adapter keeps the robot at nominal speed
    from radrv.runtime.instance import instance_of

    state_of_param = instance_of(load_config()).state_of_param

    for name in ("P2", "P3", "P4", "P7", "P8", "P9", "p10"):
        n = est.beliefs["nominal"][state_of_param(name)].count
        p = truth[name]
        # Four binomial standard errors, plus the prior's pull c0/(c0+n) (c0 = 1, |p0 - p| <= 1).
        tolerance = 4 * math.sqrt(p * (1 - p) / n) + 1 / (1 + n)
        assert n >= 60, (name, n)
        assert params[name] == pytest.approx(p, abs=tolerance), (name, n)


def test_ageing_follows_a_drift_that_plain_counting_averages_away() -> None:
    base = load_scenario("drifting")
    scenario = msgspec.structs.replace(base, drift=[msgspec.structs.replace(base.drift[0], at_episode=30)])
    pipeline = built(with_estimator(alpha=1.05, c0=1.0), scenario, seed=8)
    ctl, aged = pipeline.controller("r1"), pipeline.estimator("r1")
    plain = built(with_estimator(alpha=1.0, c0=1.0), scenario, seed=8).estimator("r1")
    bus = LocalBus([Alternating(), ctl, pipeline.observer("r1"), aged, plain])
    errors: dict[str, list[float]] = {"aged": [], "plain": []}
    k, seen, drift_at = 0, 0, None
    while ctl.episode < 55:
        bus.tick(k * 20_000_000)
        k += 1
        n = aged.beliefs["nominal"][0].count
        if drift_at is None and ctl.episode >= 30:
            drift_at = n
        # After the drift, once ageing has had ~40 observations (its memory at a = 1.05) to forget:
        if n != seen and drift_at is not None and n >= drift_at + 40:
            after = ctl.truth()["P2"]
            errors["aged"].append(abs(aged.params("nominal")["P2"] - after))
            errors["plain"].append(abs(plain.params("nominal")["P2"] - after))
        seen = n
    mean_error = {name: sum(e) / len(e) for name, e in errors.items()}
    assert len(errors["aged"]) >= 30
    # Plain counting stays biased towards the ~230 observations from before the drift (by > 0.1 here:
    # 0.11-0.17 over seeds 8-15); the aged error is the noise of ~40 effective observations, no bias.
    assert mean_error["plain"] > 0.1 and mean_error["aged"] < mean_error["plain"], mean_error
