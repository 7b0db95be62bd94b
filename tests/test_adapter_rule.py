"""The adaptive decision rule's pure functions (``services/adapter/rule.py``), table by table:
whether a guard holds, a mode's judgement, the mode chosen, the mitigation chosen at a snag."""

from __future__ import annotations

import pytest
from radrv.runtime.messages import SPEED_MODES, Verdict
from radrv.services.adapter.rule import (
    ModeJudgement,
    choose_mitigation,
    choose_mode,
    holds_now,
    judge,
    margin_of,
)

DELTA = 0.1  # a guard holds with posterior probability >= 0.9
FLOOR = 0.2  # [adapter] min_mitigation_success
MARGIN = 0.02  # [adapter] choice_margin
GUARD = ("H1", "H3")


def v(name: str = "H1", value: float | None = 0.05, *, op: str = "<=", bound: float | None = 0.1,
      confidence: float | None = None, margin: float | None = None, mode: str = "nominal") -> Verdict:
    return Verdict(name=name, text="", value=value, mode=mode, bound_op=op, bound=bound, margin=margin,
                   confidence=confidence)


# -- margin_of -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("verdict", "expected"), [
    (v(value=0.05, op="<=", bound=0.1), 0.05),
    (v(value=0.15, op="<", bound=0.1), -0.05),
    (v(value=0.95, op=">=", bound=0.9), 0.05),
    (v(value=0.85, op=">", bound=0.9), -0.05),
    (v(value=0.05, bound=0.1, margin=-1.0), -1.0),  # the verifier's own margin first
    (v(value=None, bound=0.1), None),  # an infinite value: no margin to compute
    (v(value=0.05, bound=None), None),
    (v(value=0.05, op="", bound=0.1), None),
])
def test_margin_of(verdict: Verdict, expected: float | None) -> None:
    assert margin_of(verdict) == (None if expected is None else pytest.approx(expected))


# -- holds_now -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("verdict", "before", "pending", "holds"), [
    # a confidence decides, against 1 - delta, whatever the point value
    (v(confidence=0.95), None, False, True),
    (v(confidence=0.9), None, False, True),  # exactly 1 - delta
    (v(confidence=0.89), True, False, False),
    (v(confidence=0.0), True, False, False),
    (v(value=0.5, confidence=0.95), None, False, True),  # point value violated, but likely enough
    (v(value=0.01, confidence=0.5), True, False, False),  # point value holds, but not likely enough
    # without a confidence (a verifier drawing no samples), the point value decides
    (v(value=0.05), None, False, True),
    (v(value=0.1), None, False, True),  # on the bound
    (v(value=0.15), True, False, False),
    (v(value=0.95, op=">=", bound=0.9), None, False, True),
    (v(value=0.85, op=">=", bound=0.9), True, False, False),
    (v(value=None), True, False, False),  # infinite: no margin, does not hold
    # a pending (fast) set only takes a holding guard away, never grants one
    (v(value=0.05), True, True, True),
    (v(value=0.05), False, True, False),
    (v(value=0.05), None, True, False),  # the first set for it
    (v(value=0.15), True, True, False),
    (v(value=0.15), False, True, False),
    (v(value=None), True, True, False),
])
def test_holds_now(verdict: Verdict, before: bool | None, pending: bool, holds: bool) -> None:
    assert holds_now(verdict, DELTA, before, pending) is holds


@pytest.mark.parametrize(("delta", "confidence", "holds"), [
    (0.2, 0.8, True), (0.2, 0.79, False), (0.05, 0.94, False), (0.05, 0.96, True)])
def test_holds_now_reads_delta(delta: float, confidence: float, holds: bool) -> None:
    assert holds_now(v(confidence=confidence), delta, None, False) is holds


# -- judge -----------------------------------------------------------------------------------------
def at(mode: str, **readings: tuple[float | None, float | None]) -> dict[str, Verdict]:
    """A mode's verdicts by name: ``H1=(value, confidence)`` (H1 bound <= 0.1, H3 <= 0.3, H5 >= 0.95)."""
    bounds = {"H1": ("<=", 0.1), "H3": ("<=", 0.3), "H5": (">=", 0.95)}
    return {name: v(name, value, op=bounds[name][0], bound=bounds[name][1], confidence=c, mode=mode)
            for name, (value, c) in readings.items()}


def holding(verdicts: dict[str, Verdict], pending: bool = False) -> dict[str, bool]:
    return {name: holds_now(x, DELTA, None, pending) for name, x in verdicts.items()}


def test_judge_all_guards_hold_tightest_first() -> None:
    verdicts = at("nominal", H1=(0.05, 0.97), H3=(0.1, 0.93), H5=(0.0, 0.0))
    j = judge("nominal", verdicts, GUARD, holding(verdicts))
    assert j.holds and j.mode == "nominal" and j.failing == () and j.missing == ()
    assert [g.name for g in j.guards] == ["H3", "H1"]  # the least confident first; H5 is not guarded


def test_judge_without_confidences_orders_by_margin() -> None:
    verdicts = at("compliant", H1=(0.09, None), H3=(0.1, None))
    j = judge("compliant", verdicts, GUARD, holding(verdicts))
    assert j.holds and [g.name for g in j.guards] == ["H1", "H3"]  # margins 0.01, 0.2


@pytest.mark.parametrize(("readings", "failing"), [
    ({"H1": (0.05, 0.89), "H3": (0.1, 0.99)}, ["H1"]),
    ({"H1": (0.05, 0.99), "H3": (0.1, 0.5)}, ["H3"]),
    ({"H1": (0.05, 0.3), "H3": (0.1, 0.5)}, ["H1", "H3"]),  # tightest first
    ({"H1": (0.2, None), "H3": (0.1, None)}, ["H1"]),
])
def test_judge_a_guard_that_does_not_hold_fails_the_mode(readings, failing: list[str]) -> None:
    verdicts = at("nominal", **readings)
    j = judge("nominal", verdicts, GUARD, holding(verdicts))
    assert not j.holds and [g.name for g in j.failing] == failing and j.missing == ()


def test_judge_a_guard_without_a_verdict_or_bound_fails_the_mode() -> None:
    verdicts = {**at("nominal", H1=(0.05, 0.99)), "H3": v("H3", 0.1, op="", bound=None)}
    j = judge("nominal", verdicts, GUARD, holding(verdicts))
    assert not j.holds and j.failing == () and j.missing == ("H3",)
    only = at("nominal", H3=(0.1, 0.99))
    assert judge("nominal", only, GUARD, holding(only)).missing == ("H1",)


def test_judge_goes_by_holding_not_by_the_verdicts() -> None:
    """Which guards hold is the caller's (``holds_now``, with what held before): judge only reads it."""
    verdicts = at("nominal", H1=(0.05, 0.99), H3=(0.1, 0.99))
    assert not judge("nominal", verdicts, GUARD, {"H1": True}).holds  # H3 not known to hold
    assert [g.name for g in judge("nominal", verdicts, GUARD, {"H1": True, "H3": False}).failing] == ["H3"]


def test_judge_without_a_guard_list_guards_every_bounded_property() -> None:
    verdicts = {**at("nominal", H1=(0.05, 0.99), H5=(0.0, 0.0)), "M": v("M", 3.0, op="", bound=None)}
    j = judge("nominal", verdicts, [], holding(verdicts))
    assert not j.holds and [g.name for g in j.guards] == ["H5", "H1"]
    assert [g.name for g in j.failing] == ["H5"]
    assert not judge("nominal", {}, [], {}).holds  # nothing to guard: nothing known to be safe


def test_describe_names_values_and_confidences_failing_first() -> None:
    verdicts = at("nominal", H1=(0.031, 0.99), H3=(0.41, 0.62))
    j = judge("nominal", verdicts, GUARD, holding(verdicts))
    assert j.describe(DELTA) == "nominal fails: H3 0.41 <= 0.3 (P 0.62), H1 0.031 <= 0.1 (P 0.99)"
    ok = at("compliant", H1=(0.02, None), H3=(0.1, None))  # no posterior drawn: it claims no probability
    assert judge("compliant", ok, GUARD, holding(ok)).describe(0.2) == \
        "compliant meets its bounds: H1 0.02 <= 0.1, H3 0.1 <= 0.3"
    missing = at("nominal", H1=(None, 0.95))
    assert judge("nominal", missing, GUARD, holding(missing)).describe(DELTA) == \
        "nominal fails: H1 inf <= 0.1 (P 0.95), H3 not verified"
    assert judge("nominal", {}, [], {}).describe(DELTA) == "nominal fails: no guard"


# -- choose_mode -----------------------------------------------------------------------------------
def judgements(nominal: dict[str, tuple[float | None, float | None]],
               compliant: dict[str, tuple[float | None, float | None]]) -> list[ModeJudgement]:
    out = []
    for mode, readings in zip(SPEED_MODES, (nominal, compliant), strict=True):
        verdicts = at(mode, **readings)
        out.append(judge(mode, verdicts, GUARD, holding(verdicts)))
    return out


HOLDS = {"H1": (0.05, 0.95), "H3": (0.1, 0.99)}
FAILS = {"H1": (0.05, 0.95), "H3": (0.1, 0.6)}
POINT_HOLDS = {"H1": (0.05, None), "H3": (0.1, None)}
POINT_FAILS = {"H1": (0.15, None), "H3": (0.1, None)}


@pytest.mark.parametrize(("nominal", "compliant", "mode", "holds"), [
    (HOLDS, HOLDS, "nominal", True),  # the fastest that holds
    (HOLDS, FAILS, "nominal", True),
    (FAILS, HOLDS, "compliant", True),
    (FAILS, FAILS, "compliant", False),  # none holds: the safest
    (POINT_HOLDS, POINT_FAILS, "nominal", True),
    (POINT_FAILS, POINT_HOLDS, "compliant", True),
    (POINT_FAILS, POINT_FAILS, "compliant", False),
    ({"H1": (0.05, 0.95)}, HOLDS, "compliant", True),  # H3 not verified at nominal
    ({}, {}, "compliant", False),
])
def test_choose_mode(nominal, compliant, mode: str, holds: bool) -> None:
    chosen = choose_mode(judgements(nominal, compliant))
    assert (chosen.mode, chosen.holds) == (mode, holds)


def test_choose_mode_wants_every_mode_fastest_first() -> None:
    with pytest.raises(AssertionError):
        choose_mode(judgements(HOLDS, HOLDS)[::-1])
    with pytest.raises(AssertionError):
        choose_mode(judgements(HOLDS, HOLDS)[:1])


# -- choose_mitigation -----------------------------------------------------------------------------
def what_if(hri: float | None, autonomous: float | None, c_hri: float | None = None,
            c_autonomous: float | None = None) -> dict[str, float]:
    values = {"mitigation_success_hri": hri, "mitigation_success_autonomous": autonomous,
              "confidence_hri": c_hri, "confidence_autonomous": c_autonomous, "abort_share": 0.01}
    return {k: x for k, x in values.items() if x is not None}


@pytest.mark.parametrize(("values", "keep", "action"), [
    # without confidences: viable when the value reaches the floor; the higher one
    (what_if(0.95, 0.7), "autonomous", "hri"),
    (what_if(0.6, 0.9), "hri", "autonomous"),
    (what_if(0.1, 0.5), "hri", "autonomous"),
    (what_if(0.5, 0.1), "autonomous", "hri"),
    (what_if(0.2, 0.1), "autonomous", "hri"),  # on the floor: viable
    (what_if(0.1, 0.15), "hri", "abort"),
    (what_if(0.0, 0.0), "autonomous", "abort"),
    # with confidences: viable when P(success >= floor) >= 1 - delta, whatever the value
    (what_if(0.95, 0.7, 0.5, 0.95), "hri", "autonomous"),
    (what_if(0.7, 0.95, 0.95, 0.8), "autonomous", "hri"),
    (what_if(0.9, 0.8, 0.99, 0.99), "autonomous", "hri"),  # both viable: the higher value
    (what_if(0.8, 0.9, 0.9, 0.9), "hri", "autonomous"),
    (what_if(0.95, 0.9, 0.89, 0.5), "hri", "abort"),  # values well above the floor, not likely enough
    (what_if(0.1, 0.05, 0.95, 0.95), "autonomous", "hri"),  # the confidence decides, not the floor
    # one confidence known, the other not: each by what it has
    (what_if(0.9, 0.5, 0.3, None), "hri", "autonomous"),
    (what_if(0.1, 0.05, None, 0.99), "hri", "autonomous"),
    (what_if(0.9, 0.1, None, 0.99), "autonomous", "hri"),
])
def test_choose_mitigation(values: dict[str, float], keep, action: str) -> None:
    choice = choose_mitigation(values, DELTA, FLOOR, keep, MARGIN)
    assert choice is not None and choice.action == action


@pytest.mark.parametrize(("keep", "hri", "autonomous", "action"), [
    ("hri", 0.80, 0.81, "hri"),  # better, within the choice margin: stay
    ("hri", 0.80, 0.83, "autonomous"),  # clearly better: switch
    ("autonomous", 0.81, 0.80, "autonomous"),
    ("autonomous", 0.83, 0.80, "hri"),
    ("autonomous", 0.80, 0.80, "autonomous"),
    ("hri", 0.80, 0.80, "hri"),
])
def test_choose_mitigation_switches_only_for_the_choice_margin(keep, hri: float, autonomous: float,
                                                                action: str) -> None:
    for confidences in ((None, None), (0.95, 0.95)):
        choice = choose_mitigation(what_if(hri, autonomous, *confidences), DELTA, FLOOR, keep, MARGIN)
        assert choice is not None and choice.action == action


def test_choose_mitigation_leaves_a_choice_that_is_no_longer_viable() -> None:
    """Kept for its hysteresis only while viable: the other, though lower, when it is not."""
    choice = choose_mitigation(what_if(0.81, 0.80, 0.5, 0.95), DELTA, FLOOR, "hri", MARGIN)
    assert choice is not None and choice.action == "autonomous"


@pytest.mark.parametrize("values", [{}, what_if(0.9, None), what_if(None, 0.9),
                                    {"confidence_hri": 0.99, "confidence_autonomous": 0.99}])
def test_choose_mitigation_without_what_if_values_is_none(values: dict[str, float]) -> None:
    assert choose_mitigation(values, DELTA, FLOOR, "hri", MARGIN) is None


def test_the_mitigation_choice_says_what_it_compared() -> None:
    chosen = choose_mitigation(what_if(0.95, 0.7), DELTA, FLOOR, "autonomous", MARGIN)
    assert chosen is not None
    assert (chosen.action, chosen.property, chosen.value, chosen.bound) == (
        "hri", "mitigation_success_hri", 0.95, 0.7)  # the bound: the rival's value
    assert chosen.reason == "snag: hri (hri 0.95, autonomous 0.7)"
    sure = choose_mitigation(what_if(0.95, 0.7, 0.5, 0.97), DELTA, FLOOR, "hri", MARGIN)
    assert sure is not None and (sure.action, sure.value, sure.bound) == ("autonomous", 0.7, 0.95)
    assert sure.reason == "snag: autonomous (hri 0.95 (P >= 0.2: 0.50), autonomous 0.7 (P >= 0.2: 0.97))"


def test_an_abort_names_the_best_mitigation_and_the_floor() -> None:
    none = choose_mitigation(what_if(0.1, 0.15), DELTA, FLOOR, "hri", MARGIN)
    assert none is not None
    assert (none.action, none.property, none.value, none.bound) == (
        "abort", "mitigation_success_autonomous", 0.15, FLOOR)
    # without confidences the values alone decided: the reason claims no posterior probability
    assert none.reason.startswith("snag: no mitigation reaches 0.2 (hri 0.1, autonomous 0.15)")
    unlikely = choose_mitigation(what_if(0.9, 0.95, 0.6, 0.7), 0.2, FLOOR, "hri", MARGIN)
    assert unlikely is not None and unlikely.action == "abort" and unlikely.value == 0.95
    assert "P >= 0.8" in unlikely.reason and "(P >= 0.2: 0.70)" in unlikely.reason
    tie = choose_mitigation(what_if(0.1, 0.1), DELTA, FLOOR, "hri", MARGIN)
    assert tie is not None and tie.property == "mitigation_success_hri"  # a tie: the one kept
