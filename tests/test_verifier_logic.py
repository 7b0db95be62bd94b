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
from radrv.runtime.messages import SPEED_MODES, BranchPosterior, Estimate, ModeBelief, VerdictSet, encode
from radrv.services.verifier.logic import PropertyInfo, Statistics, VerifierLogic, VerifierSettings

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


NOMINAL = {"P2": 0.25, "P4": 0.6, "P5": 0.5, "P6": 0.3, "P9": 0.7}
COMPLIANT = {**NOMINAL, "P2": 0.1, "P9": 0.85}  # fewer snags at the slower speed


def estimate(seq: int = 3, posteriors: tuple[BranchPosterior, ...] = (),
             compliant_posteriors: tuple[BranchPosterior, ...] | None = None,
             nominal: Mapping[str, float] = NOMINAL, compliant: Mapping[str, float] = COMPLIANT) -> Estimate:
    """An estimate with a belief per speed mode (the compliant one's posteriors: the nominal's
    unless given)."""
    at_compliant = posteriors if compliant_posteriors is None else compliant_posteriors
    return Estimate(robot="r1", stamp_ns=42, seq=seq, modes=(
        ModeBelief(mode="nominal", params=dict(nominal), observations={"s0": 20}, posteriors=posteriors),
        ModeBelief(mode="compliant", params=dict(compliant), observations={"s0": 5},
                   posteriors=at_compliant)))


def one_mode(seq: int, params: Mapping[str, float]) -> Estimate:
    """The same parameters at every speed mode, without posteriors."""
    return estimate(seq=seq, nominal=params, compliant=params)


def beta_cdf(x: float, a: int, b: int) -> float:
    """Regularised incomplete beta for integer a, b: a binomial tail (independent of numpy)."""
    n = a + b - 1
    return sum(math.comb(n, j) * x**j * (1 - x) ** (n - j) for j in range(a, n + 1))


def verdicts(out: list, mode: str = "nominal") -> dict:
    """One mode's verdicts of the one set in ``out``, by name."""
    [(topic, msg)] = out
    assert topic == keys.VERDICT and isinstance(msg, VerdictSet)
    assert [v.mode for v in msg.verdicts] == [m for m in SPEED_MODES for _ in HandEvaluator.properties]
    return msg.at(mode)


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
    assert all(x.mode == "nominal" for x in v.values())


def test_each_mode_is_judged_at_its_own_point() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    out = logic.handle(keys.ESTIMATE, estimate())
    nominal, compliant = verdicts(out, "nominal"), verdicts(out, "compliant")
    assert set(nominal) == set(compliant) == {"Q", "R", "M"}
    assert all(v.mode == "compliant" for v in compliant.values())
    # compliant P2 = 0.1: Q = 0.1 (margin 0.2), R = 0.1 * 0.6 = 0.06 (margin -0.14)
    assert compliant["Q"].value == 0.1 and compliant["Q"].margin == pytest.approx(0.2)
    assert compliant["R"].value == pytest.approx(0.06) and compliant["R"].margin == pytest.approx(-0.14)
    assert nominal["Q"].value == 0.25 and nominal["R"].value == pytest.approx(0.15)
    # each mode's gradient is at its own point: dR/dP4 = P2
    assert compliant["R"].gradient == {"P2": 0.6, "P4": 0.1}
    assert nominal["R"].gradient == {"P2": 0.6, "P4": 0.25}
    # ``points``: the modes' points, fastest first, restricted to the artifact's parameters
    assert list(logic.points(estimate())) == list(SPEED_MODES)
    assert logic.points(estimate())["compliant"] == {p: COMPLIANT[p] for p in HandEvaluator.parameters}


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


# the compliant mode's s0: fewer suspected snags, P2 ~ Beta(2, 18)
POST_COMPLIANT = BranchPosterior(state=0, targets=(0, 1, 2), params=("P9", "P2", ""), alpha=(17.0, 2.0, 1.0))


def test_confidences_are_each_mode_s_own_posterior() -> None:
    n = 4000
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=n, seed=2, defer_confidence=False))
    out = logic.handle(keys.ESTIMATE, estimate(posteriors=(POST,), compliant_posteriors=(POST_COMPLIANT,)))
    for mode, (a, b) in (("nominal", (5, 15)), ("compliant", (2, 18))):
        v = verdicts(out, mode)
        # Q holds iff P2 <= 0.3; R holds iff P2 * P4 >= 0.2 with P4 = 0.6 (no posterior): P2 >= 1/3
        for name, truth in (("Q", beta_cdf(0.3, a, b)), ("R", 1 - beta_cdf(1 / 3, a, b))):
            sigma = math.sqrt(max(truth * (1 - truth), 1 / n) / n)
            assert abs(v[name].confidence - truth) < 4 * sigma, (mode, name)
        assert v["M"].confidence is None  # no bound, no confidence
    assert verdicts(out, "compliant")["Q"].confidence > verdicts(out, "nominal")["Q"].confidence
    stats = logic.statistics(estimate(posteriors=(POST,), compliant_posteriors=(POST_COMPLIANT,)),
                             logic.points(estimate()))
    assert isinstance(stats, Statistics)
    assert set(stats.confidences) == set(stats.gradients) == set(SPEED_MODES)
    assert all(set(c) == {"Q", "R"} for c in stats.confidences.values())  # bounded properties only
    # a mode without posteriors: its confidences are its verdicts (1 or 0), the other mode's drawn
    half = logic.handle(keys.ESTIMATE, estimate(posteriors=(POST,), compliant_posteriors=()))
    compliant = verdicts(half, "compliant")
    assert compliant["Q"].confidence == 1.0 and compliant["R"].confidence == 0.0
    assert 0 < verdicts(half, "nominal")["Q"].confidence < 1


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
        p = {k: np.asarray(v, dtype=float) for k, v in points.items()}
        return {"mitigation": (p["P5"] + 2 * p["P6"]) / 4, "snag": np.full_like(p["P5"], 0.25)}

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {}


def test_what_if_keeps_the_learned_abort_share_in_both_choices() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0, decision=DECISION),
                          what_if=HandWhatIf())
    [(_, msg)] = logic.handle(keys.ESTIMATE, estimate())
    e = 1 - 0.5 - 0.3
    assert set(msg.what_if) == {"abort_share", "mitigation_success_hri", "mitigation_success_autonomous"}
    assert msg.what_if["abort_share"] == pytest.approx(e)
    assert msg.what_if["mitigation_success_hri"] == pytest.approx(1 - e)  # P5 = 1-e, P6 = 0
    assert msg.what_if["mitigation_success_autonomous"] == pytest.approx(2 * (1 - e))  # P5 = 0, P6 = 1-e
    no_what_if = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    assert no_what_if.handle(keys.ESTIMATE, estimate())[0][1].what_if == {}


# the decision state s4: HRI (P5), autonomous (P6), abort (the rest) with counts 10, 6, 4:
# the abort share e = 1 - P5 - P6 ~ Beta(4, 16)
POST_DECISION = BranchPosterior(state=4, targets=(5, 6, 8), params=("P5", "P6", ""), alpha=(10.0, 6.0, 4.0))


def what_if_logic(floor: float, samples: int = 4000) -> VerifierLogic:
    return VerifierLogic(HandEvaluator(), VerifierSettings(samples=samples, seed=3, decision=DECISION,
                                                           mitigation_floor=floor, defer_confidence=False),
                         what_if=HandWhatIf())


def test_what_if_confidences_are_the_posterior_probability_of_reaching_the_abort_margin() -> None:
    n = 4000
    msg = estimate(posteriors=(POST, POST_DECISION))
    [(_, done)] = what_if_logic(0.7, n).handle(keys.ESTIMATE, msg)
    conf = done.what_if
    assert {"confidence_hri", "confidence_autonomous"} <= set(conf)
    assert all(0.0 <= conf[k] <= 1.0 for k in ("confidence_hri", "confidence_autonomous"))
    # HRI succeeds with 1 - e >= 0.7 iff e <= 0.3; autonomous with 2 (1 - e) >= 0.7 iff e <= 0.65
    expected = {"confidence_hri": beta_cdf(0.3, 4, 16), "confidence_autonomous": beta_cdf(0.65, 4, 16)}
    for key, truth in expected.items():
        sigma = math.sqrt(max(truth * (1 - truth), 1 / n) / n)
        assert abs(conf[key] - truth) < 4 * sigma, key
    assert 0 < conf["confidence_hri"] < conf["confidence_autonomous"]
    # the point's what-if stays beside them
    assert conf["mitigation_success_hri"] == pytest.approx(0.8)


def test_what_if_confidences_are_certain_when_the_decision_is_not_drawn() -> None:
    # posteriors of s0 only: P5 = 0.5, P6 = 0.3 in every draw, HRI succeeds 0.8, autonomous 1.6
    msg = estimate(posteriors=(POST,))
    for floor, hri, autonomous in ((0.2, 1.0, 1.0), (0.9, 0.0, 1.0), (1.7, 0.0, 0.0)):
        what_if = what_if_logic(floor, 200).handle(keys.ESTIMATE, msg)[0][1].what_if
        assert (what_if["confidence_hri"], what_if["confidence_autonomous"]) == (hri, autonomous), floor
    # no posterior at all: nothing drawn, no confidences (the adapter has the point's what-if)
    bare = what_if_logic(0.2, 200).handle(keys.ESTIMATE, estimate())[0][1].what_if
    assert "confidence_hri" not in bare and "mitigation_success_hri" in bare
    # a fast set of a deferring verifier has none yet; its complete set does
    deferring = VerifierLogic(HandEvaluator(), VerifierSettings(samples=200, decision=DECISION),
                              what_if=HandWhatIf())
    fast = deferring.handle(keys.ESTIMATE, msg)[0][1]
    assert fast.confidence_pending and "confidence_hri" not in fast.what_if
    [(_, complete)] = deferring.tick(0)
    assert complete.what_if["confidence_hri"] == 1.0
    assert complete.what_if["abort_share"] == fast.what_if["abort_share"]


def test_warm_up_publishes_nothing_and_changes_no_state() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=100, decision=DECISION),
                          what_if=HandWhatIf())
    logic.warm_up()
    assert logic.last is None and not logic.pending and logic.tick(0) == []


def test_missing_parameter_skips_and_a_wrong_what_if_artifact_is_refused() -> None:
    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=0))
    partial = one_mode(9, {"P2": 0.1})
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
    msg = estimate(seq=7, posteriors=(POST,), compliant_posteriors=(POST_COMPLIANT,))
    points = logic.points(msg)
    local = logic.statistics(msg, points)
    child = ConfidenceProcess(logic)
    try:
        assert child(msg, points) == local
        assert all(set(c) == {"Q", "R"} for c in local.confidences.values())  # bounded properties only
        assert local.confidences["nominal"] != local.confidences["compliant"]
        # no posteriors, nothing to draw
        assert child(estimate(seq=8), points).confidences == {mode: {} for mode in SPEED_MODES}
    finally:
        child.close()
    with pytest.raises(RuntimeError, match="gone"):
        child(msg, points)


def test_work_submitted_ahead_is_collected_by_its_own_call_in_any_order() -> None:
    """Questions go to the child as soon as they are submitted; each call gets its own answer,
    also when the calls come in another order than the questions, or with one never submitted;
    a submission nobody collects takes nothing from the others."""
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=300))
    msgs = [estimate(seq=s, posteriors=(POST,)) for s in (1, 2, 3, 4)]
    point = logic.points(msgs[0])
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
    outside_msg = estimate(seq=4, nominal={"P2": 0.7, "P4": 0.5, "P5": 0.5, "P6": 0.3})
    outside = logic.handle(keys.ESTIMATE, outside_msg)[0][1]
    assert inside.outside_region == () and outside.outside_region == ("P2",)  # the nominal point's
    assert verdicts([(keys.VERDICT, outside)])["Q"].value == pytest.approx(0.7)
    assert verdicts([(keys.VERDICT, outside)], "compliant")["Q"].value == pytest.approx(0.1)


def test_work_never_collected_ends_quietly_with_the_child(capfd: pytest.CaptureFixture[str]) -> None:
    """``replay --check`` submits estimates it reads ahead; the check may stop before collecting
    them (a difference, the end of the file): the child then goes without a word."""
    from radrv.services.verifier.offload import ConfidenceProcess

    logic = VerifierLogic(HandEvaluator(), VerifierSettings(samples=400_000))  # still drawing at close
    point = logic.points(estimate())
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
            child(msg, logic.points(msg))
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
        def __call__(self, msg: Estimate, points: dict[str, dict[str, float]]) -> Statistics:
            raise AssertionError("prefetch only submits")

        def submit(self, msg: Estimate, points: dict[str, dict[str, float]]) -> None:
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
    point = logic.points(msgs[0])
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
    point = logic.points(msgs[0])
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
    point = logic.points(msgs[0])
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
