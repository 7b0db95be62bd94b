"""The adapter's policy: the delta rule per speed mode, fast and complete verdict sets, the
mitigation choice and aborts at a snag, dwell, re-issue, lost dependencies, the baselines."""

from __future__ import annotations

import copy
import itertools
import random
from dataclasses import dataclass, field

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection, load_config
from radrv.runtime.messages import Command, ControllerState, TaggedEvent, Verdict, VerdictSet
from radrv.services.adapter import policy, rule
from radrv.services.adapter.policy import AdapterLogic

S = 1_000_000_000
DELTA = 0.1  # the tests' delta (not the shipped one): a guard holds with posterior probability >= 0.9
SAFE = (0.02, 0.05)  # H1, H3 at compliant speed unless a test says otherwise: both well within bound


def mode_verdicts(mode: str, h1: float | None, h3: float | None, p1: float | None,
                  p3: float | None) -> tuple[Verdict, ...]:
    """One mode's verdicts: H1 (bound <= 0.1) and H3 (<= 0.3) guarded, H5 not; ``None`` for H1 or
    H3: the verifier sent none (``p1``, ``p3``: their confidences, None without)."""
    out = []
    if h1 is not None:
        out.append(Verdict(name="H1", text="P<=0.1 [ F s=8 ]", value=h1, mode=mode, bound_op="<=", bound=0.1,
                           satisfied=h1 <= 0.1, margin=0.1 - h1, confidence=p1))
    if h3 is not None:  # no margin given: the adapter computes it from value and bound
        out.append(Verdict(name="H3", text="C_S2 * P=? [ F s=2 ] <= MAX_C2", value=h3, mode=mode,
                           bound_op="<=", bound=0.3, confidence=p3))
    out.append(Verdict(name="H5", text="never holds", value=0.0, mode=mode, bound_op=">=", bound=0.95,
                       satisfied=False, margin=-0.95, confidence=None if p1 is None else 0.0))
    return tuple(out)


def verdicts(t_s: float, h1: float | None = 0.05, h3: float | None = 0.1, *, p1: float | None = None,
             p3: float | None = None, compliant: tuple[float | None, float | None] = SAFE,
             compliant_p: tuple[float | None, float | None] | None = None, pending: bool = False,
             what_if: dict[str, float] | None = None, seq: int = 0) -> VerdictSet:
    """A verdict set at ``t_s``: H1, H3 at nominal (confidences ``p1``, ``p3``), at compliant speed
    ``compliant`` (confidences ``compliant_p``: by default 0.99 where nominal has confidences).
    ``pending``: the fast set, without confidences (those given are ignored)."""
    if compliant_p is None:
        compliant_p = (None if p1 is None else 0.99, None if p3 is None else 0.99)
    if pending:
        p1 = p3 = None
        compliant_p = (None, None)
    every = mode_verdicts("nominal", h1, h3, p1, p3) + mode_verdicts("compliant", *compliant, *compliant_p)
    return VerdictSet(robot="r1", stamp_ns=round(t_s * S), estimate_seq=seq, what_if=what_if or {},
                      confidence_pending=pending, verdicts=every)


def state(t_s: float, mode: str) -> ControllerState:
    return ControllerState(robot="r1", stamp_ns=round(t_s * S), mode=mode, episode=0, speed_scale=1.0,
                           force_limit_n=30.0)


def commands(out) -> list[Command]:
    assert all(topic == keys.COMMAND for topic, _ in out)
    return [m for _, m in out]


def actions(out) -> list[str]:
    return [c.action for c in commands(out)]


def adapter(**kw) -> AdapterLogic:
    kw.setdefault("delta", DELTA)
    return AdapterLogic("r1", msgspec.convert(kw, AdapterSection))


def reissued(a: AdapterLogic, t_s: float) -> Command:
    """The standing command as re-sent by the tick after ``t_s``."""
    [c] = commands(a.tick(round((t_s + AdapterSection().reissue_s) * S)))
    return c


# -- the delta rule --------------------------------------------------------------------------------
def test_compliant_until_the_first_verdict_then_continue() -> None:
    a = adapter()
    first = commands(a.tick(0))
    assert [c.action for c in first] == ["compliant"] and "no verdict" in first[0].reason
    # Before the dwell is over, verdicts that allow nominal speed do not end compliant mode ...
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, p1=0.95, p3=0.99))) == []
    # ... after it, they do, and the reason names the tightest guard: the least likely to hold.
    [cont] = commands(a.handle(keys.VERDICT, verdicts(6.0, p1=0.95, p3=0.99)))
    assert cont.action == "continue"
    assert (cont.property, cont.value, cont.bound) == ("H1", 0.05, 0.1)
    assert (cont.speed_scale, cont.force_limit_n) == (1.0, 30.0)


def test_nominal_when_every_nominal_guard_holds_with_probability_1_minus_delta() -> None:
    for p1, p3 in ((0.9, 0.9), (0.95, 0.99), (1.0, 1.0)):
        a = adapter(min_dwell_s=0.0)
        assert actions(a.handle(keys.VERDICT, verdicts(0.0, p1=p1, p3=p3))) == ["continue"], (p1, p3)


@pytest.mark.parametrize(("p1", "p3", "failing"), [(0.89, 0.99, "H1"), (0.99, 0.5, "H3"), (0.3, 0.6, "H1"),
                                                   (0.0, 0.0, "H1")])
def test_compliant_when_a_nominal_guard_is_less_likely_to_hold(p1: float, p3: float, failing: str) -> None:
    a = adapter(min_dwell_s=0.0)
    assert actions(a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95))) == ["continue"]
    [c] = commands(a.handle(keys.VERDICT, verdicts(1.0, p1=p1, p3=p3)))
    assert c.action == "compliant" and c.property == failing  # the least likely first
    assert (c.speed_scale, c.force_limit_n) == (0.5, 20.0)
    assert c.reason.startswith("compliant (nominal fails: ")
    assert "; compliant meets P >= 0.9: " in c.reason


def test_the_confidence_decides_not_the_point_value() -> None:
    a = adapter(min_dwell_s=0.0)
    # the point value violates H3's bound, but it holds with posterior probability 0.95: nominal
    assert actions(a.handle(keys.VERDICT, verdicts(0.0, h3=0.35, p1=0.99, p3=0.95))) == ["continue"]
    # the point values hold, but H1 only with posterior probability 0.8: compliant
    assert actions(a.handle(keys.VERDICT, verdicts(1.0, h1=0.01, p1=0.8, p3=0.99))) == ["compliant"]


def test_delta_sets_how_likely_a_guard_must_hold() -> None:
    for delta, action in ((0.1, "compliant"), (0.2, "continue")):
        a = adapter(min_dwell_s=0.0, delta=delta)
        assert actions(a.handle(keys.VERDICT, verdicts(0.0, p1=0.85, p3=0.99))) == [action], delta


def test_the_reason_names_each_modes_values_and_confidences() -> None:
    a = adapter(min_dwell_s=0.0)
    [c] = commands(a.handle(keys.VERDICT, verdicts(0.0, h3=0.41, p1=0.99, p3=0.62, compliant=(0.031, 0.2),
                                                   compliant_p=(0.97, 0.93))))
    assert c.reason == ("compliant (nominal fails: H3 0.41 <= 0.3 (P 0.62), H1 0.05 <= 0.1 (P 0.99); "
                        "compliant meets P >= 0.9: H3 0.2 <= 0.3 (P 0.93), H1 0.031 <= 0.1 (P 0.97))")
    assert (c.property, c.value, c.bound) == ("H3", 0.41, 0.3)
    [n] = commands(a.handle(keys.VERDICT, verdicts(1.0, p1=0.97, p3=0.95)))
    assert n.reason == ("nominal (nominal meets P >= 0.9: H3 0.1 <= 0.3 (P 0.95), H1 0.05 <= 0.1 (P 0.97); "
                        "compliant meets P >= 0.9: H1 0.02 <= 0.1 (P 0.99), H3 0.05 <= 0.3 (P 0.99))")
    assert (n.property, n.value, n.bound) == ("H3", 0.1, 0.3)


def test_when_no_mode_meets_its_guards_the_safest() -> None:
    a = adapter(min_dwell_s=0.0)
    [c] = commands(a.handle(keys.VERDICT, verdicts(0.0, p1=0.5, p3=0.99, compliant=SAFE,
                                                   compliant_p=(0.7, 0.99))))
    assert c.action == "compliant" and c.property == "H1"
    assert c.reason.startswith("no mode meets its guards, the safest: compliant (nominal fails: "
                               "H1 0.05 <= 0.1 (P 0.50)")
    assert "; compliant fails: H1 0.02 <= 0.1 (P 0.70)" in c.reason


def test_a_guard_without_a_verdict_at_nominal_is_not_known_to_hold() -> None:
    a = adapter(min_dwell_s=0.0)
    assert actions(a.handle(keys.VERDICT, verdicts(0.0, p1=0.99, p3=0.99))) == ["continue"]
    [c] = commands(a.handle(keys.VERDICT, verdicts(1.0, h3=None, p1=0.99)))
    assert c.action == "compliant" and "H3 not verified" in c.reason


def test_a_verifier_without_samples_decides_by_the_point_values() -> None:
    """Verdicts without confidences, not pending: the point value against the bound."""
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0))
    [c] = commands(a.handle(keys.VERDICT, verdicts(1.0, h3=0.45)))
    assert c.action == "compliant" and (c.property, c.value, c.bound) == ("H3", 0.45, 0.3)
    assert "nominal fails: H3 0.45 <= 0.3, H1 0.05 <= 0.1;" in c.reason and "(P " not in c.reason
    assert actions(a.handle(keys.VERDICT, verdicts(2.0, h3=0.3))) == ["continue"]  # on the bound: holds


# -- fast (pending) and complete sets --------------------------------------------------------------
def test_a_first_fast_set_never_grants_nominal() -> None:
    a = adapter(min_dwell_s=0.0)
    assert actions(a.handle(keys.VERDICT, verdicts(0.0, pending=True))) == ["compliant"]
    assert reissued(a, 10.0).action == "compliant"  # no dwell: only the verdicts hold it
    assert commands(a.handle(keys.VERDICT, verdicts(20.0, pending=True))) == []
    # its confidences
    assert actions(a.handle(keys.VERDICT, verdicts(20.0, p1=0.95, p3=0.95))) == ["continue"]


def test_a_fast_set_violating_a_nominal_guard_makes_it_compliant_at_once() -> None:
    a = adapter()  # the 5 s dwell holds compliant mode, never continue
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95))
    assert a.standing is not None and a.standing.action == "continue"
    [c] = commands(a.handle(keys.VERDICT, verdicts(0.5, h1=0.15, pending=True)))
    assert c.action == "compliant" and (c.property, c.value) == ("H1", 0.15)
    assert "nominal fails: H1 0.15 <= 0.1" in c.reason
    # a later fast set whose point values hold gives nothing back; the complete set does (after the dwell)
    assert commands(a.handle(keys.VERDICT, verdicts(10.0, pending=True))) == []
    assert reissued(a, 10.0).action == "compliant"
    assert actions(a.handle(keys.VERDICT, verdicts(11.0, p1=0.95, p3=0.95))) == ["continue"]


def test_a_fast_set_without_violation_keeps_the_decision() -> None:
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95))
    # continue stays continue while its confidences come (a fast set cannot know them) ...
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, h1=0.09, pending=True))) == []
    assert reissued(a, 1.0).action == "continue"
    # ... and compliant stays compliant
    assert actions(a.handle(keys.VERDICT, verdicts(2.0, p1=0.5, p3=0.95))) == ["compliant"]
    assert commands(a.handle(keys.VERDICT, verdicts(3.0, h1=0.01, h3=0.01, pending=True))) == []
    assert reissued(a, 3.0).action == "compliant"


def test_a_fast_set_violating_only_at_compliant_speed_keeps_nominal() -> None:
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95))
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, compliant=(0.5, 0.9), pending=True))) == []
    assert reissued(a, 1.0).action == "continue"


def test_without_what_if_values_the_default_mitigation() -> None:
    a = adapter(default_mitigation="hri")
    assert actions(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation"))) == ["hri"]


# -- dwell, re-issue -------------------------------------------------------------------------------
def test_a_compliant_command_held_for_the_dwell_time_says_so() -> None:
    a = adapter()  # min dwell 5 s
    a.tick(0)
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, p1=0.95, p3=0.99))) == []
    held = reissued(a, 1.0)
    assert held.action == "compliant" and held.property == "H1" and held.value == 0.05
    assert held.reason.startswith("staying compliant for the minimum 5 s, then: nominal (nominal meets "
                                  "P >= 0.9")
    assert "no verdict" not in held.reason


def actions_over_oscillation(**kw) -> list[str]:
    a = adapter(**kw)
    a.tick(0)
    seen = []
    for i in range(240):  # H1's confidence alternates 0.85 / 0.95 around 1 - delta, every half second
        t = 0.5 * i
        seen += actions(a.handle(keys.VERDICT, verdicts(t, p1=0.85 if i % 2 else 0.95, p3=0.99)))
        for c in commands(a.tick(round(t * S) + S // 4)):
            if not seen or seen[-1] != c.action:
                seen.append(c.action)
    return [x for i, x in enumerate(seen) if i == 0 or seen[i - 1] != x]


def test_the_dwell_limits_flapping_on_a_confidence_oscillating_around_1_minus_delta() -> None:
    flapping = actions_over_oscillation(min_dwell_s=0.0)
    assert len(flapping) > 200  # at every verdict set
    held = actions_over_oscillation(min_dwell_s=5.0)  # at most one nominal stretch per dwell
    assert held[0] == "compliant" and held.count("continue") <= 120 / 5 + 1


def test_commands_are_reissued_before_they_expire() -> None:
    a = adapter(policy="fixed")
    stamps = []
    for k in range(0, 10 * S + 1, S // 10):
        stamps += [c.stamp_ns for c in commands(a.tick(k))]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert stamps[0] == 0 and len(stamps) > 20
    assert max(gaps) < AdapterSection().valid_for_s * S


def test_discomfort_makes_it_compliant_for_a_while() -> None:
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95))
    ev = TaggedEvent(robot="r1", stamp_ns=S, kind="discomfort", source="chat")
    [c] = commands(a.handle(keys.EVENT, ev))
    assert c.action == "compliant"
    assert c.reason.startswith("user reported discomfort: compliant for 10 s (nominal meets P >= 0.9")
    assert commands(a.tick(5 * S))[0].action == "compliant"
    assert commands(a.tick(12 * S))[0].action == "continue"


# -- at a snag -------------------------------------------------------------------------------------
HRI_BETTER = {"mitigation_success_hri": 0.95, "mitigation_success_autonomous": 0.7}


def test_mitigation_choice_compares_the_what_if_values() -> None:
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, what_if=HRI_BETTER))
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    assert c.action == "hri" and c.reason == "snag: hri (hri 0.95, autonomous 0.7)"
    assert (c.property, c.value, c.bound) == ("mitigation_success_hri", 0.95, 0.7)
    # The same stop reported again is not a new decision.
    assert commands(a.handle(keys.CONTROLLER_STATE, state(1.1, "mitigation"))) == []
    a.handle(keys.CONTROLLER_STATE, state(2.0, "hri"))
    # Autonomous is better now, but within the choice margin: stay with HRI ...
    a.handle(keys.VERDICT, verdicts(3.0, what_if={"mitigation_success_hri": 0.80,
                                                  "mitigation_success_autonomous": 0.81}))
    assert actions(a.handle(keys.CONTROLLER_STATE, state(4.0, "mitigation"))) == ["hri"]
    a.handle(keys.CONTROLLER_STATE, state(5.0, "hri"))
    # ... clearly better: switch.
    a.handle(keys.VERDICT, verdicts(6.0, what_if={"mitigation_success_hri": 0.6,
                                                  "mitigation_success_autonomous": 0.9}))
    assert actions(a.handle(keys.CONTROLLER_STATE, state(7.0, "mitigation"))) == ["autonomous"]


def test_a_mitigation_is_viable_when_it_reaches_the_floor_with_probability_1_minus_delta() -> None:
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95, what_if={
        **HRI_BETTER, "confidence_hri": 0.5, "confidence_autonomous": 0.95}))
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    assert c.action == "autonomous"  # HRI's success is higher, but not likely enough to reach the floor
    assert c.reason == "snag: autonomous (hri 0.95 (P >= 0.2: 0.50), autonomous 0.7 (P >= 0.2: 0.95))"


@pytest.mark.parametrize("what_if", [
    {"mitigation_success_hri": 0.1, "mitigation_success_autonomous": 0.15},  # below the floor
    {**HRI_BETTER, "confidence_hri": 0.85, "confidence_autonomous": 0.6},  # not likely enough
])
def test_abort_when_no_mitigation_is_viable(what_if: dict[str, float]) -> None:
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, h1=0.5, what_if=what_if))
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    certainty = " with P >= 0.9" if any(k.startswith("confidence_") for k in what_if) else ""
    assert c.action == "abort" and c.reason.startswith(f"snag: no mitigation reaches 0.2{certainty} (")
    assert c.bound == 0.2


def test_a_severe_violation_aborts_at_the_snag_not_while_dressing() -> None:
    a = adapter(abort_margins={"H1": 0.3})
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
    assert actions(a.handle(keys.VERDICT, verdicts(1.0, 0.35, compliant=(0.35, 0.1)))) == ["compliant"]
    # compliant already: dressing on
    assert commands(a.handle(keys.VERDICT, verdicts(2.0, 0.45, compliant=(0.45, 0.1)))) == []
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation")))
    assert c.action == "abort" and c.reason.startswith("snag, and severe at compliant speed: H1 violated")
    assert (c.property, c.value, c.bound) == ("H1", 0.45, 0.1)
    # below the abort margin the snag is mitigated as usual
    b = adapter(abort_margins={"H1": 0.3})
    b.handle(keys.VERDICT, verdicts(1.0, 0.35, compliant=(0.35, 0.1)))
    assert actions(b.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation"))) == ["autonomous"]


def test_severity_is_judged_at_the_speed_the_robot_would_go_on_at() -> None:
    """Severe at nominal speed, fine at compliant speed, where the robot would go on: mitigated."""
    a = adapter(abort_margins={"H1": 0.3})
    a.handle(keys.VERDICT, verdicts(1.0, 0.45, p1=0.0, p3=0.99, compliant_p=(0.95, 0.99)))
    assert actions(a.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation"))) == ["autonomous"]
    # severe at the nominal speed it would go on at (its guards hold by their confidences): abort
    b = adapter(abort_margins={"H3": 0.3})
    b.handle(keys.VERDICT, verdicts(1.0, h3=0.65, p1=0.95, p3=0.95))
    [c] = commands(b.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation")))
    assert c.action == "abort" and "severe at nominal speed: H3 violated" in c.reason


def test_after_the_user_failed_too_often_it_recovers_autonomously() -> None:
    a = adapter(hri_retries=1)
    a.handle(keys.VERDICT, verdicts(0.0, what_if=HRI_BETTER))
    chosen = []
    for i in range(3):  # stop, ask, the user cannot help: three times in one snag
        chosen += actions(a.handle(keys.CONTROLLER_STATE, state(2.0 * i, "mitigation")))
        a.handle(keys.CONTROLLER_STATE, state(2.0 * i + 1, chosen[-1]))
    assert chosen == ["hri", "hri", "autonomous"]
    assert a.history[-1].reason.startswith("snag: the user could not help 2 times; autonomous")
    # A new snag starts afresh.
    a.handle(keys.CONTROLLER_STATE, state(10.0, "nominal"))
    assert actions(a.handle(keys.CONTROLLER_STATE, state(11.0, "mitigation"))) == ["hri"]


def test_a_fast_set_keeps_the_last_known_mitigation_confidences() -> None:
    """A fast set's what-if has values only: HRI, not viable by the last confidences, stays so."""
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95, seq=0, what_if={
        **HRI_BETTER, "confidence_hri": 0.5, "confidence_autonomous": 0.95}))
    a.handle(keys.VERDICT, verdicts(1.0, pending=True, seq=1, what_if=HRI_BETTER))
    assert a.what_if["confidence_hri"] == 0.5
    assert actions(a.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation"))) == ["autonomous"]


def test_a_user_who_failed_too_often_is_not_asked_and_an_unviable_recovery_aborts() -> None:
    a = adapter(hri_retries=0)
    a.handle(keys.VERDICT, verdicts(0.0, what_if={"mitigation_success_hri": 0.9,
                                                  "mitigation_success_autonomous": 0.05}))
    assert actions(a.handle(keys.CONTROLLER_STATE, state(0.0, "mitigation"))) == ["hri"]
    a.handle(keys.CONTROLLER_STATE, state(1.0, "hri"))
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation")))
    assert c.action == "abort"  # autonomous recovery alone is left, and it does not reach the floor
    assert c.reason.startswith("snag: the user could not help 1 times; no mitigation left reaches 0.2")


# -- policies, determinism, configuration -----------------------------------------------------------
def test_fixed_policy_ignores_verdicts_and_always_recovers_autonomously() -> None:
    a = adapter(policy="fixed")
    assert actions(a.tick(0)) == ["continue"]
    bad = verdicts(0.1, 0.9, p1=0.0, p3=0.0, what_if={"mitigation_success_hri": 0.99,
                                                      "mitigation_success_autonomous": 0.1})
    assert commands(a.handle(keys.VERDICT, bad)) == []
    assert actions(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation"))) == ["autonomous"]


def test_compliant_policy_is_always_compliant_and_recovers_autonomously() -> None:
    a = adapter(policy="compliant")
    assert actions(a.tick(0)) == ["compliant"]
    assert commands(a.handle(keys.VERDICT, verdicts(0.1, p1=1.0, p3=1.0, what_if=HRI_BETTER))) == []
    assert reissued(a, 20.0).action == "compliant"
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(21.0, "mitigation")))
    assert c.action == "autonomous" and c.reason == "compliant policy: always autonomous recovery"


def test_none_policy_says_nothing() -> None:
    a = adapter(policy="none")
    assert a.tick(0) == [] and a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")) == []
    assert a.handle(keys.VERDICT, verdicts(2.0)) == []


def test_same_inputs_same_commands() -> None:
    def trace() -> list[bytes]:
        a = adapter()
        out = a.tick(0)
        for i in range(50):
            out += a.handle(keys.VERDICT, verdicts(0.3 * i, 0.05 + 0.004 * (i % 7), pending=i % 3 == 0,
                                                   p1=0.8 + 0.03 * (i % 5), p3=0.95))
            out += a.tick(round(0.3 * i * S) + 1)
        return [msgspec.json.encode(m) for _, m in out]
    assert trace() == trace()


@pytest.mark.parametrize("bad", [{"reissue_s": 2.0}, {"compliant_speed": 2.0}, {"min_dwell_s": -1.0},
                                 {"delta": 0.0}, {"delta": 1.0}, {"delta": -0.1}, {"enter_margin": 0.02},
                                 {"leave_margin": 0.02}, {"policy": "cautious"}])
def test_config_checks(bad) -> None:
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert(bad, AdapterSection)


def test_a_configuration_with_the_margins_of_old_says_what_replaced_them(tmp_path) -> None:
    path = tmp_path / "old.toml"
    path.write_text("[adapter]\nenter_margin = 0.02\n")
    with pytest.raises(RadrvError, match=r"adapter.enter_margin is gone: .*adapter.delta"):
        load_config(path)


def shipped_bound(name: str) -> float:
    """A property's bound as the default verifier reads it (rad_snag_runtime.pctl, compiled)."""
    from radrv.services.pipeline import Pipeline

    [prop] = [p for p in Pipeline(load_config()).verifier("r1").evaluator.properties if p.name == name]
    assert prop.bound is not None
    return prop.bound


def test_the_default_aborts_where_going_on_costs_more_than_stopping() -> None:
    """H3's abort level is C_S8, the abort's own cost: beyond it, continuing is expected to cost more."""
    cfg = load_config()
    level = shipped_bound("H3") + cfg.adapter.abort_margins["H3"]
    assert level == pytest.approx(cfg.verifier.constants["C_S8"])
    for h3, action in ((level - 0.01, "autonomous"), (level + 0.01, "abort")):
        a = AdapterLogic("r1", cfg.adapter)
        a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
        guarded = commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05, h3=h3, compliant=(0.05, h3))))
        out = commands(a.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation")))
        assert [c.action for c in guarded + out] == ["compliant", action]


def test_the_papers_example_guard_is_a_shipped_preset() -> None:
    """``--config paper-guard``: compliant above an escalation risk of 0.5, abort above 0.8."""
    cfg = load_config("paper-guard").adapter
    assert cfg.guard == ["escalation_risk"] and shipped_bound("escalation_risk") == 0.5
    a = AdapterLogic("r1", msgspec.structs.replace(cfg, min_dwell_s=0.0))
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))

    def risk(t_s: float, p: float) -> VerdictSet:
        return VerdictSet(robot="r1", stamp_ns=round(t_s * S), estimate_seq=0, what_if={}, verdicts=tuple(
            x for mode in ("nominal", "compliant") for x in (
                Verdict(name="escalation_risk", text="P<=0.5 [ s!=9 U s=2 ]", value=p, mode=mode,
                        bound_op="<=", bound=0.5),
                Verdict(name="H3", text="", value=10 * p, mode=mode, bound_op="<=", bound=0.3))))

    assert actions(a.handle(keys.VERDICT, risk(1.0, 0.3))) == ["continue"]
    assert actions(a.handle(keys.VERDICT, risk(2.0, 0.6))) == ["compliant"]
    assert actions(a.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation"))) == [
        "autonomous"]  # a snag at risk 0.6: mitigated
    a.handle(keys.CONTROLLER_STATE, state(4.0, "compliant"))
    a.handle(keys.VERDICT, risk(5.0, 0.85))
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(6.0, "mitigation")))
    assert c.action == "abort" and c.property == "escalation_risk"


# -- lost dependencies -----------------------------------------------------------------------------
def test_a_lost_dependency_makes_it_compliant_at_once_then_stops_then_resumes_with_a_dwell() -> None:
    a = adapter(min_dwell_s=2.0, dependency_stop_s=5.0)
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
    assert actions(a.handle(keys.VERDICT, verdicts(1.0, p1=0.95, p3=0.95))) == ["continue"]
    assert a.dependency("estimator", True, round(1.5 * S)) == []  # first seen: nothing was lost
    [lost] = commands(a.dependency("estimator", False, 2 * S))
    assert lost.action == "compliant" and "estimator lost" in lost.reason and lost.stamp_ns == 2 * S
    # fresh verdicts from before the loss change nothing while it lasts
    assert commands(a.handle(keys.VERDICT, verdicts(3.0, p1=0.95, p3=0.95))) == []
    assert commands(a.tick(round(6.9 * S)))[0].action == "compliant"  # re-sent
    [stop] = commands(a.tick(7 * S))
    assert stop.action == "abort" and "controlled stop" in stop.reason
    [back] = commands(a.dependency("estimator", True, 9 * S))
    assert back.action == "compliant" and "estimator back after 7.0 s" in back.reason
    assert reissued(a, 10.0).action == "compliant"  # the dwell counts from the return
    assert actions(a.tick(round(11.1 * S))) == ["continue"]


def test_a_lost_verifier_at_a_snag_leaves_the_choice_to_the_default() -> None:
    a = adapter(default_mitigation="autonomous")
    a.handle(keys.VERDICT, verdicts(0.0, what_if={"mitigation_success_hri": 0.9,
                                                  "mitigation_success_autonomous": 0.5}))
    a.dependency("verifier", False, S)
    [c] = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    assert c.action == "autonomous" and "verifier lost" in c.reason


def test_the_fixed_policy_depends_on_nothing() -> None:
    a = adapter(policy="fixed")
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
    assert a.dependency("verifier", False, S) == []


def test_a_deep_copy_shares_only_values_and_goes_its_own_way() -> None:
    """``replay --check`` tries histories on deep copies: the adapter copies each of its containers
    once (the per-mode verdicts and holdings twice) and shares their contents, which is right only
    while every attribute is a value or a dict or list of values (an attribute added later that is
    not fails here)."""
    a = adapter()
    for t, h1 in ((1.0, 0.05), (2.0, 0.5), (3.0, 0.05)):
        a.handle(keys.VERDICT, verdicts(t, h1, p1=0.95, p3=0.95, what_if={"mitigation_success_hri": 0.8}))
    a.handle(keys.CONTROLLER_STATE, state(3.5, "mitigation"))
    a.dependency("estimator", False, 4_000_000_000)
    twin = copy.deepcopy(a)

    def value(x: object) -> bool:
        """Frozen (a message, the configuration), or atoms and tuples of them."""
        if isinstance(x, msgspec.Struct):
            return bool(type(x).__struct_config__.frozen)
        return isinstance(x, (int, float, str, bool, type(None), tuple)) and hash(x) is not None

    per_mode = ("verdicts", "holding")
    for name, attr in vars(a).items():
        if name in per_mode:
            assert getattr(twin, name) is not attr, name
            for mode, inner in attr.items():
                assert value(mode) and isinstance(inner, dict), name
                assert getattr(twin, name)[mode] is not inner, name
                assert all(value(k) and value(x) for k, x in inner.items()), name
        elif isinstance(attr, dict):
            assert getattr(twin, name) is not attr, name
            assert all(value(k) and value(x) for k, x in attr.items()), name
        elif isinstance(attr, list):
            assert getattr(twin, name) is not attr and all(value(x) for x in attr), name
        else:
            assert value(attr), name
    assert vars(twin) == vars(a) and a.history and a.verdicts["nominal"] and a.lost
    twin.handle(keys.VERDICT, verdicts(9.0, 0.9, p1=0.0))
    assert a.verdicts["nominal"]["H1"].value == 0.05 and twin.verdicts["nominal"]["H1"].value == 0.9
    assert a.holding["nominal"]["H1"] and not twin.holding["nominal"]["H1"]


# -- the safety property, over random inputs --------------------------------------------------------
GUARDS = ("H1", "H3")


@dataclass
class Tally:
    """What the random runs went through (so a run that never tries the rule shows)."""

    unsafe: list[str] = field(default_factory=list)  # continue, though the sets do not allow nominal
    mispredicted: list[str] = field(default_factory=list)  # without a dwell: not what the sets call for
    continued: int = 0  # inputs after which the standing command was continue
    denied: int = 0  # complete sets that took nominal away from a standing continue
    kept: int = 0  # fast sets after which continue stood
    refused: int = 0  # fast sets that took nominal away
    exact: int = 0  # runs without dwell, whose standing command the test predicts


def nominal_granted(vs: VerdictSet, delta: float, before: bool) -> bool:
    """Whether every guard holds at nominal, as far as the sets up to ``vs`` tell: by a complete
    set's confidences (its point values, without), and a fast set only takes it away."""
    nominal = vs.at("nominal")
    ok = []
    for name in GUARDS:
        v = nominal.get(name)
        margin = None if v is None else rule.margin_of(v)
        if v is not None and v.confidence is not None and not vs.confidence_pending:
            ok.append(v.confidence >= 1 - delta)
        else:
            ok.append(margin is not None and margin >= 0)
    return all(ok) and (before or not vs.confidence_pending)


def random_set(rng: random.Random, t_s: float, seq: int, delta: float) -> VerdictSet:
    kind = rng.choices(["pending", "complete", "point"], weights=[4, 5, 1])[0]

    def confidence() -> float | None:
        if kind != "complete":
            return None
        return rng.choice([rng.random(), rng.uniform(1 - delta - 0.03, 1 - delta + 0.03), 1 - delta, 1.0,
                           rng.uniform(1 - delta, 1.0)])

    def value(bound: float) -> float | None:
        return None if rng.random() < 0.03 else rng.uniform(0.0, 1.6 * bound)  # None: not verified

    what_if = {"mitigation_success_hri": rng.random(), "mitigation_success_autonomous": rng.random()}
    return verdicts(t_s, value(0.1), value(0.3), p1=confidence(), p3=confidence(), pending=kind == "pending",
                    compliant=(value(0.1), value(0.3)), compliant_p=(confidence(), confidence()), seq=seq,
                    what_if=what_if)


def random_run(rng: random.Random, tally: Tally, sets: int = 30) -> None:
    """One random sequence of ``sets`` verdict sets, ticks, discomfort, snags and lost services."""
    delta = rng.choice([0.05, 0.1, 0.2, 0.3])
    dwell = rng.choice([0.0, 0.0, 1.0, 5.0])
    hold = 2.0
    a = adapter(delta=delta, min_dwell_s=dwell, discomfort_hold_s=hold, dependency_stop_s=3.0)
    t = 0.0
    granted = False
    discomfort_until = -1.0
    lost: set[str] = set()
    a.tick(0)

    def check(what: str, out) -> None:
        standing = a.standing.action if a.standing is not None else None
        sent = [c.action for c in commands(out)]
        if (standing == "continue" or "continue" in sent) and not granted:
            tally.unsafe.append(f"t={t:.2f} after {what}: continue, though a guard is not known to hold "
                                    f"at nominal (delta {delta}): {a.standing}")
        if dwell == 0.0 and not what.endswith("back"):  # back from a controlled stop: compliant first
            tally.exact += what == "a complete set"
            expected = granted and not t < discomfort_until and not lost
            if (standing == "continue") != expected:
                tally.mispredicted.append(f"t={t:.2f} after {what}: {standing}, expected "
                                        f"{'continue' if expected else 'not continue'}")
        tally.continued += standing == "continue"

    for seq in range(sets):
        t += rng.choice([rng.uniform(0.01, 0.5), rng.uniform(0.5, 3.0), rng.uniform(3.0, 8.0)])
        before = a.standing.action if a.standing is not None else None
        vs = random_set(rng, t, seq, delta)
        granted = nominal_granted(vs, delta, granted)
        out = a.handle(keys.VERDICT, vs)
        check("a fast set" if vs.confidence_pending else "a complete set", out)
        after = a.standing.action if a.standing is not None else None
        if before == "continue":
            if vs.confidence_pending:
                tally.kept += after == "continue"
                tally.refused += after != "continue"
            else:
                tally.denied += after != "continue"
        for _ in range(rng.randrange(4)):  # ticks until the next set, some past the dwell
            t += rng.choice([0.1, 0.4, rng.uniform(0.0, 2.0), dwell + 0.1])
            check("a tick", a.tick(round(t * S)))
        r = rng.random()
        if r < 0.05:
            discomfort_until = t + hold
            check("discomfort", a.handle(keys.EVENT, TaggedEvent(robot="r1", stamp_ns=round(t * S),
                                                                 kind="discomfort", source="chat")))
        elif r < 0.12:
            check("a snag", a.handle(keys.CONTROLLER_STATE, state(t, rng.choice(["mitigation", "nominal"]))))
        elif r < 0.16:
            service = rng.choice(a.watches)
            alive = service in lost
            (lost.discard if alive else lost.add)(service)
            check(f"{service} {'back' if alive else 'lost'}", a.dependency(service, alive, round(t * S)))


def random_runs(runs: int = 200) -> Tally:
    tally = Tally()
    for seed in range(runs):
        random_run(random.Random(seed), tally)
    return tally


def test_never_nominal_while_a_guard_is_not_likely_enough_to_hold_at_nominal() -> None:
    """The issue's requirement: adaptive never runs nominal while the posterior probability of a
    guard violation at nominal exceeds delta. After every complete set with a nominal guard's
    confidence below 1 - delta (or, without confidences, its point value violated, or no verdict
    for it), and after every fast set since, the standing command is not continue; without a
    dwell, it is continue exactly when the sets allow it (and no discomfort, no lost service)."""
    tally = random_runs()
    assert tally.unsafe == [] and tally.mispredicted == []
    # the runs tried the rule: nominal often, taken away by complete and by fast sets, kept by fast ones
    assert tally.continued > 500 and tally.exact > 500
    assert min(tally.denied, tally.kept, tally.refused) > 50, tally


def _ignores_confidences(v: Verdict, delta: float, before: bool | None, pending: bool) -> bool:
    margin = rule.margin_of(v)
    return margin is not None and margin >= 0 and (bool(before) or not pending)


def _pending_grants(v: Verdict, delta: float, before: bool | None, pending: bool) -> bool:
    if v.confidence is not None:
        return v.confidence >= 1 - delta
    margin = rule.margin_of(v)
    return margin is not None and margin >= 0


def _delta_for_1_minus_delta(v: Verdict, delta: float, before: bool | None, pending: bool) -> bool:
    return rule.holds_now(v, 1 - delta, before, pending)


@pytest.mark.parametrize("broken", [_ignores_confidences, _pending_grants, _delta_for_1_minus_delta])
def test_the_random_runs_catch_a_broken_rule(broken, monkeypatch) -> None:
    """The property above fails for an adapter whose ``holds_now`` reads the point value where a
    confidence is known, lets a fast set grant nominal, or mistakes delta for 1 - delta."""
    monkeypatch.setattr(policy, "holds_now", broken)
    assert random_runs(40).unsafe


def test_a_late_complete_set_does_not_give_back_what_a_newer_fast_set_took_away() -> None:
    """The verifier's confidences for an estimate may come after the next estimate's fast set (its
    service publishes a fast set at once, the confidences when its helper has them; in process,
    when two estimates come within one deferred tick): that fast set's violation should stand until
    its own confidences come."""
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, p1=0.95, p3=0.95, seq=0))
    a.handle(keys.VERDICT, verdicts(1.0, pending=True, seq=1))
    assert actions(a.handle(keys.VERDICT, verdicts(2.0, h1=0.5, pending=True, seq=2))) == ["compliant"]
    late = a.handle(keys.VERDICT, verdicts(1.0, p1=0.95, p3=0.95, seq=1))  # estimate 1's confidences
    assert actions(late) == [] and a.standing is not None and a.standing.action == "compliant"
