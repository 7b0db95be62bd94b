"""VerifierLogic on a hand-made evaluator whose values, gradients and posterior laws are known."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
import pytest
from radrv.runtime import keys
from radrv.runtime.messages import BranchPosterior, Estimate, VerdictSet, encode
from radrv.services.verifier.logic import PropertyInfo, VerifierLogic, VerifierSettings

DECISION = ("P5", "P6")  # the shipped model's decision parameters (HRI, autonomous)


class HandEvaluator:
    """Q = P2 (bound <= 0.3), R = P2 * P4 (bound >= 0.2), M = P5 + 2 * P6 (no bound)."""

    parameters = ("P2", "P4", "P5", "P6")
    region: ClassVar[dict[str, tuple[float, float]]] = {"P2": (0.0, 0.5)}  # R's range only
    properties = (
        PropertyInfo("Q", "P=? [ X s=1 ]", "<=", 0.3),
        PropertyInfo("R", "P=? [ F s=4 ]", ">=", 0.2),
        PropertyInfo("M", "P=? [ F s=7 ]", "", None),
    )

    def evaluate(self, point: Mapping[str, float]) -> dict[str, float]:
        return {k: float(v) for k, v in self.evaluate_many(point).items()}

    def evaluate_many(self, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        p = {k: np.asarray(v, dtype=float) for k, v in points.items()}
        return {"Q": p["P2"], "R": p["P2"] * p["P4"], "M": p["P5"] + 2 * p["P6"]}

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"Q": {"P2": 1.0, "P4": 0.0}, "R": {"P2": point["P4"], "P4": point["P2"]},
                "M": {"P5": 1.0, "P6": 2.0}}


def estimate(seq: int = 3, posteriors: tuple[BranchPosterior, ...] = ()) -> Estimate:
    return Estimate(robot="r1", stamp_ns=42, seq=seq,
                    params={"P2": 0.25, "P4": 0.6, "P5": 0.5, "P6": 0.3, "P9": 0.7},
                    observations={"s0": 20}, posteriors=posteriors)


def beta_cdf(x: float, a: int, b: int) -> float:
    """Regularised incomplete beta for integer a, b: a binomial tail (independent of numpy)."""
    n = a + b - 1
    return sum(math.comb(n, j) * x**j * (1 - x) ** (n - j) for j in range(a, n + 1))


def verdicts(out: list) -> dict:
    [(topic, msg)] = out
    assert topic == keys.VERDICT and isinstance(msg, VerdictSet)
    return {v.name: v for v in msg.verdicts}


def test_values_bounds_margins_and_sensitivity_at_the_point() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    v = verdicts(logic.handle(keys.ESTIMATE, estimate()))
    assert v["Q"].value == 0.25 and v["Q"].satisfied is True and v["Q"].margin == pytest.approx(0.05)
    assert v["R"].value == pytest.approx(0.15) and v["R"].satisfied is False
    assert v["R"].margin == pytest.approx(-0.05)
    assert v["R"].sensitive_to == "P2"  # dR/dP2 = P4 = 0.6 > dR/dP4 = P2 = 0.25
    assert v["M"].satisfied is None and v["M"].bound is None and v["M"].sensitive_to == "P6"
    # no posterior: the confidence is the verdict itself
    assert v["Q"].confidence == 1.0 and v["R"].confidence == 0.0


POST = BranchPosterior(state=0, targets=(0, 1, 2), params=("P9", "P2", ""), alpha=(14.0, 5.0, 1.0))


def test_confidence_is_the_posterior_probability_of_the_bound() -> None:
    # s0's branches (P9, P2, rest) with counts 14, 5, 1: P2 ~ Beta(5, 15), Q holds iff P2 <= 0.3.
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=4000, seed=1, defer_confidence=False))
    v = verdicts(logic.handle(keys.ESTIMATE, estimate(posteriors=(POST,))))
    truth = beta_cdf(0.3, 5, 15)
    sigma = math.sqrt(truth * (1 - truth) / 4000)
    assert abs(v["Q"].confidence - truth) < 4 * sigma
    # the same estimate gives the same draws: replays are deterministic
    again = verdicts(logic.handle(keys.ESTIMATE, estimate(posteriors=(POST,))))
    assert again["Q"].confidence == v["Q"].confidence


def test_deferred_confidence_follows_the_same_verdicts_in_order() -> None:
    inline = VerifierLogic(HandEvaluator(), VerifierSettings(samples=500, defer_confidence=False))
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=500))
    assert logic.tick_period_s is not None and inline.tick_period_s is None
    fast = [logic.handle(keys.ESTIMATE, estimate(seq=s, posteriors=(POST,)))[0][1] for s in (1, 2)]
    assert all(f.confidence_pending and all(v.confidence is None for v in f.verdicts) for f in fast)
    final = [msg for _, msg in logic.tick(0)]
    assert logic.tick(1) == []
    expected = [inline.handle(keys.ESTIMATE, estimate(seq=s, posteriors=(POST,)))[0][1] for s in (1, 2)]
    assert final == expected  # same values, same seeded draws, estimate order kept
    assert [f.estimate_seq for f in final] == [1, 2] and not final[0].confidence_pending
    # the fast sets carry what decisions need; gradient and sensitivity come with the statistics
    assert all(v.gradient == {} and v.sensitive_to == "" for f in fast for v in f.verdicts)
    assert {v.name: v.sensitive_to for v in final[0].verdicts} == {"Q": "P2", "R": "P2", "M": "P6"}


class HandWhatIf:
    """mitigation = (P5 + 2 P6) / 4, snag = 1/4: the per-snag success is P5 + 2 P6."""

    parameters = ("P5", "P6")
    properties = (PropertyInfo("mitigation", "P=? [ F s=7 ]", "", None),
                  PropertyInfo("snag", "P=? [ F s=4 ]", "", None))

    def evaluate(self, point: Mapping[str, float]) -> dict[str, float]:
        return {"mitigation": (point["P5"] + 2 * point["P6"]) / 4, "snag": 0.25}

    def evaluate_many(self, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise AssertionError("the what-if needs two points: scalar evaluation")

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {}


def test_what_if_keeps_the_learned_abort_share_in_both_choices() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0, decision=DECISION),
                          what_if=HandWhatIf())
    [(_, msg)] = logic.handle(keys.ESTIMATE, estimate())
    e = 1 - 0.5 - 0.3
    assert msg.what_if["abort_share"] == pytest.approx(e)
    assert msg.what_if["snag_probability"] == 0.25
    assert msg.what_if["mitigation_success_hri"] == pytest.approx(1 - e)  # P5 = 1-e, P6 = 0
    assert msg.what_if["mitigation_success_autonomous"] == pytest.approx(2 * (1 - e))  # P5 = 0, P6 = 1-e
    no_what_if = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    assert no_what_if.handle(keys.ESTIMATE, estimate())[0][1].what_if == {}


def test_warm_up_publishes_nothing_and_changes_no_state() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=100, decision=DECISION),
                          what_if=HandWhatIf())
    logic.warm_up()
    assert logic.last is None and not logic.pending and logic.tick(0) == []


def test_missing_parameter_skips_and_a_wrong_what_if_artifact_is_refused() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    partial = Estimate(robot="r1", stamp_ns=1, seq=9, params={"P2": 0.1}, observations={})
    assert logic.handle(keys.ESTIMATE, partial) == []
    assert "P4" in logic.snapshot()["skipped"]["9"]
    fixed = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0, fixed={"P4": 1.0, "P5": 0, "P6": 0}))
    assert verdicts(fixed.handle(keys.ESTIMATE, partial))["R"].value == pytest.approx(0.1)
    with pytest.raises(ValueError, match="needs properties"):
        VerifierLogic(HandEvaluator(), VerifierSettings(), what_if=HandEvaluator())


def test_offloaded_confidences_equal_the_inline_ones_and_tick_has_nothing_left() -> None:
    inline = VerifierLogic(HandEvaluator(), VerifierSettings(samples=500, defer_confidence=False))
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=500))
    for s in (1, 2):
        logic.handle(keys.ESTIMATE, estimate(seq=s, posteriors=(POST,)))
    jobs = logic.offload()
    assert len(jobs) == 2 and logic.offload() == [] and logic.tick(0) == []
    done = [msg for job in jobs for _, msg in job()]
    expected = [inline.handle(keys.ESTIMATE, estimate(seq=s, posteriors=(POST,)))[0][1] for s in (1, 2)]
    assert done == expected
    assert logic.last == expected[-1]


def test_a_forked_confidence_process_gives_the_same_numbers() -> None:
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=500))
    msg = estimate(seq=7, posteriors=(POST,))
    point = logic.point(msg.params)
    local = logic.statistics(msg, point)
    child = ConfidenceProcess(logic)
    try:
        assert child(msg, point) == local and set(local[0]) == {"Q", "R"}  # bounded properties only
        assert child(estimate(seq=8), point)[0] == {}  # no posteriors, nothing to draw
    finally:
        child.close()
    with pytest.raises(RuntimeError, match="gone"):
        child(msg, point)


def test_work_submitted_ahead_is_collected_by_its_own_call_in_any_order() -> None:
    """Questions go to the child as soon as they are submitted; each call gets its own answer,
    also when the calls come in another order than the questions, or with one never submitted;
    a submission nobody collects takes nothing from the others."""
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=300))
    msgs = [estimate(seq=s, posteriors=(POST,)) for s in (1, 2, 3, 4)]
    point = logic.point(msgs[0].params)
    local = [logic.statistics(m, point) for m in msgs]
    assert len({str(x) for x in local}) == 4  # each estimate's own seeded draws
    child = ConfidenceProcess(logic)
    try:
        for m in msgs[:3]:
            child.submit(m, point)
        assert child(msgs[2], point) == local[2]
        assert child(msgs[3], point) == local[3]  # never submitted
        assert child(msgs[0], point) == local[0]  # msgs[1]'s answer is left waiting, unclaimed
        child.submit(msgs[0], point)
        assert child(msgs[0], point) == local[0]
    finally:
        child.close()


def test_an_estimate_outside_the_checked_region_is_marked_and_still_evaluated() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    inside = logic.handle(keys.ESTIMATE, estimate())[0][1]
    outside_msg = Estimate(robot="r1", stamp_ns=1, seq=4, observations={},
                           params={"P2": 0.7, "P4": 0.5, "P5": 0.5, "P6": 0.3})
    outside = logic.handle(keys.ESTIMATE, outside_msg)[0][1]
    assert inside.outside_region == () and outside.outside_region == ("P2",)
    assert verdicts([(keys.VERDICT, outside)])["Q"].value == pytest.approx(0.7)


def test_work_never_collected_ends_quietly_with_the_child(capfd: pytest.CaptureFixture[str]) -> None:
    """``replay --check`` submits estimates it reads ahead; the check may stop before collecting
    them (a difference, the end of the file): the child then goes without a word."""
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=400_000))  # still drawing at close
    point = logic.point(estimate().params)
    child = ConfidenceProcess(logic)
    for s in (1, 2, 3):
        child.submit(estimate(seq=s, posteriors=(POST,)), point)
    time.sleep(0.05)  # the child has taken them and is drawing
    proc = child._proc
    child.close()
    assert not proc.is_alive()
    assert "Error" not in capfd.readouterr().err


class StuckLogic(VerifierLogic):
    """Its statistics never come (as those of a child a busy machine leaves no core to)."""

    def statistics_many(self, items: list) -> list:
        time.sleep(600)
        return super().statistics_many(items)


def test_closing_lets_a_call_waiting_for_the_child_go_at_once() -> None:
    """A service stopping closes its verifier while an offloaded job waits for an answer: the
    child is killed, and the job fails instead of holding up the stop."""
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = StuckLogic(HandEvaluator(), VerifierSettings(samples=200))
    msg = estimate(seq=1, posteriors=(POST,))
    child = ConfidenceProcess(logic)
    failed: list[str] = []

    def call() -> None:
        try:
            child(msg, logic.point(msg.params))
        except RuntimeError as err:
            failed.append(str(err))

    waiting = threading.Thread(target=call)
    waiting.start()
    time.sleep(0.2)  # the call waits for its answer
    child.close()
    waiting.join(30)
    assert not waiting.is_alive() and failed and "gone" in failed[0]
    assert child.closed and not child._proc.is_alive()


def test_an_estimate_prefetched_is_submitted_to_the_child_only_when_it_has_draws() -> None:
    submitted: list[int] = []

    class Backend:
        def __call__(self, msg: Estimate, point: dict[str, float]) -> tuple[dict, dict]:
            raise AssertionError("prefetch only submits")

        def submit(self, msg: Estimate, point: dict[str, float]) -> None:
            submitted.append(msg.seq)

        def close(self) -> None:
            pass

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=100), offloaded=True)
    logic.statistics_backend = Backend()
    logic.prefetch(keys.ESTIMATE, estimate(seq=1, posteriors=(POST,)))
    logic.prefetch(keys.ESTIMATE, estimate(seq=2))  # nothing to draw: no statistics to begin
    assert submitted == [1] and logic.pending == deque() and logic.last is None


AHEAD = 8  # questions in flight the tests below allow (by the bytes of their estimates)


def ahead(monkeypatch: pytest.MonkeyPatch, msg: Estimate) -> None:
    """Questions in flight limited to ``AHEAD`` estimates the size of ``msg``."""
    from radrv.services.verifier import offload

    monkeypatch.setattr(offload, "AHEAD_BYTES", AHEAD * len(encode(msg)))


def test_answers_nobody_collects_give_way_and_later_questions_still_go(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``replay --check`` submits estimates it reads ahead that a verifier may never ask for (a
    service not alive then, a state restored past them); their answers must not keep later
    questions out, nor pile up for the rest of the run."""
    from radrv.services.verifier.offload import KEPT, ConfidenceProcess, _question

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=200))
    msgs = [estimate(seq=s, posteriors=(POST,)) for s in range(1, KEPT + AHEAD + 3)]
    ahead(monkeypatch, msgs[-1])
    point = logic.point(msgs[0].params)
    child = ConfidenceProcess(logic)
    try:
        for m in msgs:
            child.submit(m, point)  # also takes in the answers that have come back
            assert len(child._asked) <= AHEAD  # the rest wait their turn, unsent
            time.sleep(0.01)  # the child answers
        assert len(child._answers) <= KEPT
        assert _question(msgs[0], point) not in child._answers  # the oldest gave way ...
        assert child(msgs[0], point) == logic.statistics(msgs[0], point)  # ... and is asked again
        assert child(msgs[-1], point) == logic.statistics(msgs[-1], point)  # the last: never shut out
    finally:
        child.close()


def test_an_estimate_larger_than_the_bytes_in_flight_still_goes(monkeypatch: pytest.MonkeyPatch) -> None:
    """The budget of questions in flight admits one at least, whatever its size."""
    from radrv.services.verifier import offload

    monkeypatch.setattr(offload, "AHEAD_BYTES", 1)
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=200))
    msgs = [estimate(seq=s, posteriors=(POST,)) for s in (1, 2, 3)]
    point = logic.point(msgs[0].params)
    child = offload.ConfidenceProcess(logic)
    try:
        for m in msgs:
            child.submit(m, point)
            assert len(child._asked) == 1  # the others wait, unsent, or have been answered
        assert all(child(m, point) == logic.statistics(m, point) for m in msgs)
    finally:
        child.close()


class SlowLogic(VerifierLogic):
    """Each batch of statistics takes 0.2 s, wherever it is computed."""

    def statistics_many(self, items: list) -> list:
        time.sleep(0.2)
        return super().statistics_many(items)


def test_a_call_that_would_wait_computes_the_child_s_last_queued_question_itself(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from radrv.services.verifier.offload import ConfidenceProcess, _question

    logic = SlowLogic(HandEvaluator(), VerifierSettings(samples=200))
    msgs = [estimate(seq=s, posteriors=(POST,)) for s in range(1, AHEAD + 4)]
    ahead(monkeypatch, msgs[-1])
    point = logic.point(msgs[0].params)
    for steal in (False, True):
        child = ConfidenceProcess(logic, steal=steal)
        try:
            for m in msgs:
                child.submit(m, point)
            assert child(msgs[0], point) == logic.statistics(msgs[0], point)
            # waiting for the first, the parent took the last (the child had not been sent it)
            assert (_question(msgs[-1], point) in child._answers) is steal
            assert all(child(m, point) == logic.statistics(m, point) for m in msgs[1:])
        finally:
            child.close()
