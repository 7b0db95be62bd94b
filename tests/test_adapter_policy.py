"""The adapter's policy: bounds to compliant/abort, mitigation choice, hysteresis, re-issue, baselines."""

from __future__ import annotations

import itertools

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection
from radrv.runtime.messages import Command, ControllerState, TaggedEvent, Verdict, VerdictSet
from radrv.services.adapter.policy import AdapterLogic, describe_held, describe_tolerated

S = 1_000_000_000


def verdicts(t_s: float, h1: float, h3: float = 0.1, what_if: dict[str, float] | None = None) -> VerdictSet:
    return VerdictSet(robot="r1", stamp_ns=round(t_s * S), estimate_seq=0, what_if=what_if or {}, verdicts=(
        Verdict(name="H1", text="P<=0.1 [ F s=8 ]", value=h1, bound_op="<=", bound=0.1, satisfied=h1 <= 0.1,
                margin=0.1 - h1),
        # No margin given: the adapter computes it from value and bound.
        Verdict(name="H3", text="C_S2 * P=? [ F s=2 ] <= MAX_C2", value=h3, bound_op="<=", bound=0.3),
        Verdict(name="H5", text="never holds", value=0.0, bound_op=">=", bound=0.95, satisfied=False,
                margin=-0.95),  # not guarded by default
    ))


def state(t_s: float, mode: str) -> ControllerState:
    return ControllerState(robot="r1", stamp_ns=round(t_s * S), mode=mode, episode=0, speed_scale=1.0,
                           force_limit_n=30.0)


def commands(out) -> list[Command]:
    assert all(topic == keys.COMMAND for topic, _ in out)
    return [m for _, m in out]


def adapter(**kw) -> AdapterLogic:
    return AdapterLogic("r1", msgspec.convert(kw, AdapterSection))


def test_compliant_until_the_first_verdict_then_continue() -> None:
    a = adapter()
    first = commands(a.tick(0))
    assert [c.action for c in first] == ["compliant"] and "no verdict" in first[0].reason
    # Before the dwell is over, a satisfied verdict does not end compliant mode ...
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05))) == []
    # ... after it, it does, and the reason names the tightest guarded bound.
    cont = commands(a.handle(keys.VERDICT, verdicts(6.0, 0.05)))
    assert [c.action for c in cont] == ["continue"]
    assert cont[0].property == "H1" and cont[0].value == 0.05 and cont[0].bound == 0.1
    assert cont[0].speed_scale == 1.0 and cont[0].force_limit_n == 30.0


def test_a_violated_bound_makes_it_compliant_with_the_reason() -> None:
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, 0.05))
    out = commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05, h3=0.45)))
    assert [c.action for c in out] == ["compliant"]
    c = out[0]
    assert (c.property, c.value, c.bound) == ("H3", 0.45, 0.3)
    assert "H3 violated" in c.reason and "0.45" in c.reason and "0.3" in c.reason
    assert (c.speed_scale, c.force_limit_n) == (0.5, 20.0)


def reissued(a: AdapterLogic, t_s: float) -> Command:
    """The standing command as re-sent by the tick after ``t_s``."""
    [c] = commands(a.tick(round((t_s + AdapterSection().reissue_s) * S)))
    return c


def test_a_compliant_command_held_by_hysteresis_says_so() -> None:
    a = adapter(min_dwell_s=0.0)  # leave margin 0.02
    a.handle(keys.VERDICT, verdicts(0.0, 0.05))
    assert [c.action for c in commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05, h3=0.45)))] == ["compliant"]
    # H3 holds again (0.29 <= 0.3) but not by the leave margin: still compliant, no new command ...
    assert commands(a.handle(keys.VERDICT, verdicts(2.0, 0.05, h3=0.29))) == []
    held = reissued(a, 2.0)
    # ... and the re-sent one explains why, instead of "H3 holds".
    assert held.action == "compliant" and (held.property, held.value, held.bound) == ("H3", 0.29, 0.3)
    assert held.reason.startswith("staying compliant: H3 value 0.29 has not yet cleared the leave margin")
    assert "needs < 0.28" in held.reason and "holds" not in held.reason
    cleared = commands(a.handle(keys.VERDICT, verdicts(3.0, 0.05, h3=0.27)))  # margin 0.03 > 0.02
    assert [c.action for c in cleared] == ["continue"] and "all guarded bounds hold" in cleared[0].reason


def test_a_compliant_command_held_for_the_dwell_time_says_so() -> None:
    a = adapter()  # min dwell 5 s
    a.tick(0)
    assert commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05))) == []
    held = reissued(a, 1.0)
    assert held.action == "compliant" and held.property == "H1" and held.value == 0.05
    assert held.reason.startswith("staying compliant for the minimum 5 s, then: all guarded bounds hold")
    assert "no verdict" not in held.reason


def test_a_violation_within_the_enter_margin_continues_and_says_so() -> None:
    a = adapter(enter_margin=0.05)
    a.tick(0)
    a.handle(keys.VERDICT, verdicts(6.0, 0.05, h3=0.32))  # violated by 0.02 < 0.05: not tripped
    c = reissued(a, 6.0)
    assert c.action == "continue" and c.property == "H3"
    assert "violates bound <= 0.3 by less than the enter margin 0.05 (trips at > 0.35" in c.reason
    assert "hold" not in c.reason


def test_hysteresis_wording_for_a_lower_bound() -> None:
    v = Verdict(name="H4", text="P>=0.9 [ F s=3 ]", value=0.91, bound_op=">=", bound=0.9)
    assert "needs > 0.92" in describe_held(v, 0.01, 0.02)
    low = Verdict(name="H4", text="P>=0.9 [ F s=3 ]", value=0.88, bound_op=">=", bound=0.9)
    assert "trips at < 0.85" in describe_tolerated(low, -0.02, 0.05)


def actions_over_oscillation(**kw) -> list[str]:
    a = adapter(**kw)
    a.tick(0)
    seen = []
    for i in range(240):  # H1 alternates 0.095 / 0.105 around its bound 0.1, every half second
        t = 0.5 * i
        for c in commands(a.handle(keys.VERDICT, verdicts(t, 0.105 if i % 2 else 0.095))):
            seen.append(c.action)
        for c in commands(a.tick(round(t * S) + S // 4)):
            if not seen or seen[-1] != c.action:
                seen.append(c.action)
    return [x for i, x in enumerate(seen) if i == 0 or seen[i - 1] != x]


def test_hysteresis_prevents_flapping_on_a_value_oscillating_around_the_bound() -> None:
    # Default margins: trips at the first violation, never clears (0.095 is within the leave margin).
    assert actions_over_oscillation() == ["compliant"]
    # Without hysteresis the same input flaps at every verdict.
    flapping = actions_over_oscillation(enter_margin=0.0, leave_margin=0.0, min_dwell_s=0.0)
    assert len(flapping) > 100


def test_commands_are_reissued_before_they_expire() -> None:
    a = adapter(policy="fixed")
    stamps = []
    for k in range(0, 10 * S + 1, S // 10):
        stamps += [c.stamp_ns for c in commands(a.tick(k))]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert stamps[0] == 0 and len(stamps) > 20
    assert max(gaps) < AdapterSection().valid_for_s * S


def test_mitigation_choice_compares_the_what_if_values() -> None:
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, 0.05, what_if={"mitigation_success_hri": 0.95,
                                                         "mitigation_success_autonomous": 0.7}))
    out = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    assert [c.action for c in out] == ["hri"]
    assert out[0].property == "mitigation_success_hri" and out[0].value == 0.95 and out[0].bound == 0.7
    # The same stop reported again is not a new decision.
    assert commands(a.handle(keys.CONTROLLER_STATE, state(1.1, "mitigation"))) == []
    a.handle(keys.CONTROLLER_STATE, state(2.0, "hri"))
    # Autonomous is better now, but within the choice margin: stay with HRI ...
    a.handle(keys.VERDICT, verdicts(3.0, 0.05, what_if={"mitigation_success_hri": 0.80,
                                                         "mitigation_success_autonomous": 0.81}))
    assert [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(4.0, "mitigation")))] == ["hri"]
    a.handle(keys.CONTROLLER_STATE, state(5.0, "hri"))
    # ... clearly better: switch.
    a.handle(keys.VERDICT, verdicts(6.0, 0.05, what_if={"mitigation_success_hri": 0.6,
                                                         "mitigation_success_autonomous": 0.9}))
    assert [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(7.0, "mitigation")))] == \
        ["autonomous"]


def test_abort_when_no_mitigation_promises_enough() -> None:
    a = adapter()
    a.handle(keys.VERDICT, verdicts(0.0, 0.5, what_if={"mitigation_success_hri": 0.1,
                                                        "mitigation_success_autonomous": 0.15}))
    out = commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))
    assert [c.action for c in out] == ["abort"] and "neither" in out[0].reason


def test_without_what_if_values_the_default_mitigation() -> None:
    a = adapter(default_mitigation="hri")
    assert [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))] == ["hri"]


def test_a_severe_violation_aborts_at_the_snag_not_while_dressing() -> None:
    a = adapter(abort_margins={"H1": 0.3})
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
    assert [c.action for c in commands(a.handle(keys.VERDICT, verdicts(1.0, 0.35)))] == ["compliant"]
    assert commands(a.handle(keys.VERDICT, verdicts(2.0, 0.45))) == []  # compliant already: dressing on
    out = commands(a.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation")))
    assert [c.action for c in out] == ["abort"] and "severe" in out[0].reason and out[0].property == "H1"
    # below the abort margin the snag is mitigated as usual
    b = adapter(abort_margins={"H1": 0.3})
    b.handle(keys.VERDICT, verdicts(1.0, 0.35))
    assert [c.action for c in commands(b.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation")))] == [
        "autonomous"]


def test_discomfort_makes_it_compliant_for_a_while() -> None:
    a = adapter(min_dwell_s=0.0)
    a.handle(keys.VERDICT, verdicts(0.0, 0.05))
    ev = TaggedEvent(robot="r1", stamp_ns=S, kind="discomfort", source="chat")
    assert [c.action for c in commands(a.handle(keys.EVENT, ev))] == ["compliant"]
    assert commands(a.tick(5 * S))[0].action == "compliant"
    assert commands(a.tick(12 * S))[0].action == "continue"


def test_fixed_policy_ignores_verdicts_and_always_recovers_autonomously() -> None:
    a = adapter(policy="fixed")
    assert [c.action for c in commands(a.tick(0))] == ["continue"]
    bad = verdicts(0.1, 0.9, what_if={"mitigation_success_hri": 0.99, "mitigation_success_autonomous": 0.1})
    assert commands(a.handle(keys.VERDICT, bad)) == []
    assert [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")))] == \
        ["autonomous"]


def test_none_policy_says_nothing() -> None:
    a = adapter(policy="none")
    assert a.tick(0) == [] and a.handle(keys.CONTROLLER_STATE, state(1.0, "mitigation")) == []


def test_same_inputs_same_commands() -> None:
    def trace() -> list[bytes]:
        a = adapter()
        out = a.tick(0)
        for i in range(50):
            out += a.handle(keys.VERDICT, verdicts(0.3 * i, 0.05 + 0.004 * (i % 7)))
            out += a.tick(round(0.3 * i * S) + 1)
        return [msgspec.json.encode(m) for _, m in out]
    assert trace() == trace()


@pytest.mark.parametrize("bad", [{"reissue_s": 2.0}, {"compliant_speed": 2.0}, {"min_dwell_s": -1.0}])
def test_config_checks(bad) -> None:
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert(bad, AdapterSection)


def test_after_the_user_failed_too_often_it_recovers_autonomously() -> None:
    a = adapter(hri_retries=1)
    a.handle(keys.VERDICT, verdicts(0.0, 0.05, what_if={"mitigation_success_hri": 0.95,
                                                         "mitigation_success_autonomous": 0.7}))
    chosen = []
    for i in range(3):  # stop, ask, the user cannot help: three times in one snag
        chosen += [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(2.0 * i, "mitigation")))]
        a.handle(keys.CONTROLLER_STATE, state(2.0 * i + 1, chosen[-1]))
    assert chosen == ["hri", "hri", "autonomous"]
    # A new snag starts afresh.
    a.handle(keys.CONTROLLER_STATE, state(10.0, "nominal"))
    out = commands(a.handle(keys.CONTROLLER_STATE, state(11.0, "mitigation")))
    assert [c.action for c in out] == ["hri"]


def shipped_bound(name: str) -> float:
    """A property's bound as the default verifier reads it (rad_snag_runtime.pctl, compiled)."""
    from radrv.runtime.config import load_config
    from radrv.services.pipeline import Pipeline

    [prop] = [p for p in Pipeline(load_config()).verifier("r1").evaluator.properties if p.name == name]
    assert prop.bound is not None
    return prop.bound


def test_the_default_aborts_where_going_on_costs_more_than_stopping() -> None:
    """H3's abort level is C_S8, the abort's own cost: beyond it, continuing is expected to cost more."""
    from radrv.runtime.config import load_config

    cfg = load_config()
    level = shipped_bound("H3") + cfg.adapter.abort_margins["H3"]
    assert level == pytest.approx(cfg.verifier.constants["C_S8"])
    for h3, action in ((level - 0.01, "autonomous"), (level + 0.01, "abort")):
        a = AdapterLogic("r1", cfg.adapter)
        a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
        guarded = commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05, h3=h3)))
        out = commands(a.handle(keys.CONTROLLER_STATE, state(2.0, "mitigation")))
        assert [c.action for c in guarded + out] == ["compliant", action]


def test_the_papers_example_guard_is_a_shipped_preset() -> None:
    """``--config paper-guard``: compliant above an escalation risk of 0.5, abort above 0.8."""
    from radrv.runtime.config import load_config

    cfg = load_config("paper-guard").adapter
    assert cfg.guard == ["escalation_risk"] and shipped_bound("escalation_risk") == 0.5
    a = AdapterLogic("r1", msgspec.structs.replace(cfg, min_dwell_s=0.0))
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))

    def risk(t_s: float, p: float) -> VerdictSet:
        return VerdictSet(robot="r1", stamp_ns=round(t_s * S), estimate_seq=0, what_if={}, verdicts=(
            Verdict(name="escalation_risk", text="P<=0.5 [ s!=9 U s=2 ]", value=p, bound_op="<=", bound=0.5),
            Verdict(name="H3", text="", value=10 * p, bound_op="<=", bound=0.3)))

    assert [c.action for c in commands(a.handle(keys.VERDICT, risk(1.0, 0.3)))] == ["continue"]
    assert [c.action for c in commands(a.handle(keys.VERDICT, risk(2.0, 0.6)))] == ["compliant"]
    assert [c.action for c in commands(a.handle(keys.CONTROLLER_STATE, state(3.0, "mitigation")))] == [
        "autonomous"]  # a snag at risk 0.6: mitigated
    a.handle(keys.CONTROLLER_STATE, state(4.0, "compliant"))
    a.handle(keys.VERDICT, risk(5.0, 0.85))
    out = commands(a.handle(keys.CONTROLLER_STATE, state(6.0, "mitigation")))
    assert [c.action for c in out] == ["abort"] and out[0].property == "escalation_risk"


def test_a_lost_dependency_makes_it_compliant_at_once_then_stops_then_resumes_with_a_dwell() -> None:
    a = adapter(min_dwell_s=2.0, dependency_stop_s=5.0)
    a.handle(keys.CONTROLLER_STATE, state(0.0, "nominal"))
    assert [c.action for c in commands(a.handle(keys.VERDICT, verdicts(1.0, 0.05)))] == ["continue"]
    assert a.dependency("estimator", True, round(1.5 * S)) == []  # first seen: nothing was lost
    [lost] = commands(a.dependency("estimator", False, 2 * S))
    assert lost.action == "compliant" and "estimator lost" in lost.reason and lost.stamp_ns == 2 * S
    # fresh verdicts from before the loss change nothing while it lasts
    assert commands(a.handle(keys.VERDICT, verdicts(3.0, 0.05))) == []
    assert commands(a.tick(round(6.9 * S)))[0].action == "compliant"  # re-sent
    [stop] = commands(a.tick(7 * S))
    assert stop.action == "abort" and "controlled stop" in stop.reason
    [back] = commands(a.dependency("estimator", True, 9 * S))
    assert back.action == "compliant" and "estimator back after 7.0 s" in back.reason
    assert reissued(a, 10.0).action == "compliant"  # the dwell counts from the return
    assert [c.action for c in commands(a.tick(round(11.1 * S)))] == ["continue"]


def test_a_lost_verifier_at_a_snag_leaves_the_choice_to_the_default() -> None:
    a = adapter(default_mitigation="autonomous")
    a.handle(keys.VERDICT, verdicts(0.0, 0.05, what_if={"mitigation_success_hri": 0.9,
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
    once and shares their contents, which is right only while every attribute is a value or a
    dict or list of values (an attribute added later that is not fails here)."""
    import copy

    a = adapter()
    for t, h1 in ((1.0, 0.05), (2.0, 0.5), (3.0, 0.05)):
        a.handle(keys.VERDICT, verdicts(t, h1, what_if={"mitigation_success_hri": 0.8}))
    a.handle(keys.CONTROLLER_STATE, state(3.5, "mitigation"))
    a.dependency("estimator", False, 4_000_000_000)
    twin = copy.deepcopy(a)
    def value(x: object) -> bool:
        """Frozen (a message, the configuration), or atoms and tuples of them."""
        if isinstance(x, msgspec.Struct):
            return bool(type(x).__struct_config__.frozen)
        return isinstance(x, (int, float, str, bool, type(None), tuple)) and hash(x) is not None

    for name, attr in vars(a).items():
        if isinstance(attr, dict):
            assert getattr(twin, name) is not attr, name
            assert all(value(k) and value(v) for k, v in attr.items()), name
        elif isinstance(attr, list):
            assert getattr(twin, name) is not attr and all(value(v) for v in attr), name
        else:
            assert value(attr), name
    assert vars(twin) == vars(a) and a.history and a.verdicts and a.lost
    twin.handle(keys.VERDICT, verdicts(9.0, 0.9))
    assert a.verdicts["H1"].value == 0.05 and twin.verdicts["H1"].value == 0.9
