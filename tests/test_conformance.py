"""The conformance monitor: each observed step checked against the model the verifier checks.

Against independent truth: the paper's appendix and the runtime's instance, built with the
parameters open, on hand-written paths; and the simulated world, whose every step the runtime's
instance must explain (but for the one abort the model does not have), while the appendix, which
restarts the trajectory after every mitigated snag, cannot explain the world's.
"""

from __future__ import annotations

from collections import Counter

import msgspec
from radrv.runtime import keys
from radrv.runtime.artifact_source import shipped
from radrv.runtime.config import ModelSection, load_config
from radrv.runtime.conformance import ConformanceMonitor
from radrv.runtime.instance import OBSERVATION, build_instance, instance_of
from radrv.runtime.processor import LocalBus
from radrv.services.pipeline import Options, Pipeline
from test_observer_tracker import Script
from test_sim_loop import Alternating

PARAMS = ("P2", "P3", "P4", "P5", "P6", "P7", "P8", "P9", "p10")
COSTS = {"C_S2": 10, "C_S8": 5, "R_S7": 10, "BASE_REWARD_S3": 20}


def monitor(model: str = "rad_snag.pm", steps: int = 2, retries: int = 3) -> ConformanceMonitor:
    constants = {**COSTS, "MAX_TIME_TRAJECTORY": steps, "MAX_TIME": retries}
    shape = build_instance(shipped(model), constants, PARAMS, shipped(OBSERVATION)).shape
    return ConformanceMonitor(shape)


def walk(mon: ConformanceMonitor, path: list[int]) -> list[tuple[int, int, tuple[int, ...]]]:
    """The violations along an abstract path from s0: (src, dst, expected)."""
    out, src = [], 0
    for dst in path:
        expected = mon.step(dst)
        if expected is not None:
            out.append((src, dst, expected))
        src = dst
    return out


def test_the_model_explains_its_own_paths_and_no_longer_dwell() -> None:
    # a snag in the first of two segments, freed by the user; the appendix restarts the trajectory
    # after it, then completes; home; its completion repeats at once in the next attempt
    assert walk(monitor(), [1, 4, 5, 4, 5, 7, 0, 0, 0, 3, 9, 9, 0, 3]) == []
    # the runtime's instance resumes the trajectory after the snag (the interrupted second segment
    # is done again: s0 -> s0), and dresses again after completion
    runtime = monitor("rad_snag_runtime.pm", steps=2)
    assert walk(runtime, [1, 4, 5, 4, 5, 7, 0, 0, 3, 9, 9, 0, 0, 0, 3]) == []
    # a third segment on a 2-segment trajectory: the model had to complete (s3); after that violation
    # the monitor starts again from every s0 state, so the completion that follows conforms
    assert walk(monitor(), [0, 0, 0, 3, 9]) == [(0, 0, (3,))]
    assert walk(monitor("rad_snag_runtime.pm", steps=8), [0] * 8 + [3]) == []
    # autonomous attempts: MAX_TIME failures, then the model aborts; a fourth attempt it cannot explain
    assert walk(monitor(retries=3), [1, 4, 6, 6, 6, 6, 8]) == []
    assert walk(monitor(retries=3), [1, 4, 6, 6, 6, 6, 6]) == [(6, 6, (8,))]


def test_edges_the_model_lacks_are_violations_with_what_it_expected() -> None:
    # an abort commanded while dressing (after one of two segments: completing is not possible yet)
    assert walk(monitor(), [1, 8]) == [(1, 8, (1, 2, 4))]
    assert walk(monitor(), [1, 4, 5, 8]) == [(5, 8, (4, 7))]  # the controller's timeout during HRI


def test_the_observer_publishes_a_step_the_model_forbids_with_observed_and_expected_states() -> None:
    """The world recovers autonomously while the user is still asked (s5 -> s6), and, in a second
    session, completes the trajectory at a confirmed snag (s4 -> s3)."""
    s = Script(monitor())
    s.mode("nominal").force(6, 1).force(13, 1).mode("mitigation").mode("hri").mode("autonomous")
    steps = [(m.src, m.dst, m.conforms) for t, m in s.outputs if t == keys.TRANSITION]
    assert steps == [(0, 1, True), (1, 4, True), (4, 5, True), (5, 6, False)]
    [violation] = [m for t, m in s.outputs if t == keys.CONFORMANCE]
    assert (violation.src, violation.dst, violation.expected) == (5, 6, (4, 7))
    assert violation.cause == "autonomous_started" and violation.seq == 3
    assert s.obs.snapshot()["nonconforming"] == 1

    s = Script(monitor())
    s.mode("nominal").force(6, 1).force(13, 1).mode("mitigation").segment_done(complete=True)
    [violation] = [m for t, m in s.outputs if t == keys.CONFORMANCE]
    assert (violation.src, violation.dst, violation.expected) == (4, 3, (5, 6, 8))


def world_violations(model: str, steps: int, retries: int) -> tuple[int, Counter[tuple[int, int]]]:
    """The simulated world (snag_prone) watched against a model, both at ``steps`` segments and
    ``retries`` autonomous attempts per snag, set in [model] only: (transitions, violations by step)."""
    cfg = load_config()
    cfg = msgspec.structs.replace(
        cfg, model=ModelSection(trajectory_steps=steps, retry_budget=retries),
        verifier=msgspec.structs.replace(cfg.verifier, model=str(shipped(model))))
    pipeline = Pipeline(cfg, Options(scenario="snag_prone", seed=3, rate_hz=50.0))
    bus = LocalBus([Alternating(), pipeline.controller("r1"), pipeline.observer("r1")], record=True)
    bus.run(2e7, lambda: False, 50 * 1200)  # 20 simulated minutes
    steps_seen = [m for t, m in bus.log if t == keys.TRANSITION]
    violations = Counter((m.src, m.dst) for t, m in bus.log if t == keys.CONFORMANCE)
    assert sum(violations.values()) == sum(not m.conforms for m in steps_seen)
    return len(steps_seen), violations


def test_the_runtime_instance_explains_the_simulated_world_and_the_appendix_does_not() -> None:
    for steps, retries in ((4, 3), (8, 2)):  # the shipped instance, and another by configuration alone
        n, violations = world_violations("rad_snag_runtime.pm", steps, retries)
        assert n > 500
        # the only step the runtime's instance lacks: the controller's own abort of a snag the user
        # did not free in time (max_mitigation_s), from HRI
        assert set(violations) <= {(5, 8)}, violations
    # the appendix (its time_step range needs steps <= retries) restarts the trajectory after a
    # mitigated snag and counts the confirming step: the world completes "too early" by its count
    n, violations = world_violations("rad_snag.pm", 4, 4)
    assert violations[(0, 3)] + violations[(1, 3)] > n / 100, violations


def test_pain_without_an_abort_is_an_event_and_the_task_goes_on() -> None:
    """The paper's low level only slows down on pain: the observer reports it and keeps tracking
    (it used to jump to s2, from which the model only aborts, and stayed there); every step conforms
    and the estimator keeps learning from the segments after it."""
    from radrv.services.estimator.bayes import EstimatorLogic

    s = Script(monitor("rad_snag_runtime.pm", steps=4)).mode("nominal").force(0, 1).segment_done()
    s.say("ouch, that hurts").force(0, 1)  # pain: the controller slows down, nothing else happens
    assert s.transitions == [(0, 0)]
    assert [m.kind for t, m in s.outputs if t == keys.EVENT][-1] == "pain"
    s.segment_done().force(0, 1).segment_done().force(0, 1).segment_done(complete=True)
    s.mode("home").mode("nominal", episode=1).force(0, 1).segment_done()
    assert s.transitions == [(0, 0)] * 4 + [(0, 3), (3, 9), (9, 0), (0, 0)]
    assert not [m for t, m in s.outputs if t == keys.CONFORMANCE]
    estimator = EstimatorLogic("r1", load_config().estimator, instance_of(load_config()))
    estimates = [out for t, m in s.outputs if t == keys.TRANSITION for _, out in estimator.handle(t, m)]
    # every segment learnt from, each in the speed mode it began in
    seen = {b.mode: b.observations["s0"] for b in estimates[-1].modes}
    assert sum(seen.values()) == 5 and estimator.nonconforming == 0


def test_pain_followed_by_stop_or_repeated_reports_is_an_escalation() -> None:
    stop = Script(monitor("rad_snag_runtime.pm", steps=4)).mode("nominal").say("ouch").say("stop!")
    stop.mode("abort", reactive="pain_abort").mode("home")
    assert stop.transitions == [(0, 2), (2, 8), (8, 9)]
    reports = Script(monitor("rad_snag_runtime.pm", steps=4)).mode("nominal").say("it's too tight")
    reports.say("it's too tight").say("it's too tight").mode("abort", reactive="discomfort_abort")
    assert reports.transitions == [(0, 2), (2, 8)] and reports.causes[0] == "discomfort_abort"
    assert not [m for t, m in stop.outputs + reports.outputs if t == keys.CONFORMANCE]
