"""The estimator against hand-computed cases of the paper's formula and a direct evaluation of it."""

from __future__ import annotations

import json
import random
from typing import Any

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import EstimatorSection, load_config
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import SPEED_MODES, Estimate, ModeBelief, SpeedMode, Transition
from radrv.services.estimator.bayes import EstimatorLogic

PRIORS = {"P2": 0.3, "P3": 0.3, "P4": 0.6, "P5": 0.5, "P6": 0.45, "P7": 0.6, "P8": 0.3, "P9": 0.5,
          "p10": 0.5}

INSTANCE = instance_of(load_config())


def transition(src: int, dst: int, stamp_s: float = 0.0, seq: int = 0,
               mode: SpeedMode = "nominal") -> Transition:
    return Transition(robot="r1", stamp_ns=round(stamp_s * 1e9), seq=seq, src=src, dst=dst,
                      src_name="", dst_name="", cause="test", mode=mode)


def feed(est: EstimatorLogic, steps: list[tuple[int, int, float]], mode: SpeedMode = "nominal") -> Estimate:
    out = []
    for src, dst, t in steps:
        out = est.handle(keys.TRANSITION, transition(src, dst, t, mode=mode))
    assert len(out) == 1 and out[0][0] == keys.ESTIMATE
    msg = out[0][1]
    assert isinstance(msg, Estimate)
    return msg


def make(alpha: float, c0: float = 2.0, unit: str = "observations", **kw: Any) -> EstimatorLogic:
    """One prior weight ``c0`` for every state unless ``state_c0`` says otherwise (not the shipped ones)."""
    section = EstimatorSection(c0=c0, alpha=alpha, time_unit=unit, priors=PRIORS, **{"state_c0": {}, **kw})
    return EstimatorLogic("r1", section, INSTANCE)


def nominal(est: Estimate) -> ModeBelief:
    """The nominal speed's belief: what a step without a mode (nominal by default) is credited to."""
    return est.belief("nominal")


def test_no_ageing_hand_computed() -> None:
    # s0: P9, P9, P2 with c0 = 2, alpha = 1: mean(P9) = 2/3, mean(P2) = 1/3, k = 3.
    est = feed(make(1.0), [(0, 0, 1), (0, 0, 2), (0, 1, 3)])
    assert nominal(est).params["P9"] == pytest.approx(2 / 5 * 0.5 + 3 / 5 * 2 / 3)  # 0.6
    assert nominal(est).params["P2"] == pytest.approx(2 / 5 * 0.3 + 3 / 5 * 1 / 3)  # 0.32
    assert nominal(est).observations["s0"] == 3 and nominal(est).observations["s1"] == 0
    assert nominal(est).params["P3"] == 0.3  # untouched states keep their prior


def test_ageing_hand_computed() -> None:
    # alpha = 2, times 1, 2, 3: weights 1/4, 1/2, 1; W = 7/4, sum(P9) = 3/4, sum(P2) = 1.
    est = feed(make(2.0), [(0, 0, 1), (0, 0, 2), (0, 1, 3)])
    assert nominal(est).params["P9"] == pytest.approx(0.4 * 0.5 + 0.6 * 3 / 7)
    assert nominal(est).params["P2"] == pytest.approx(0.4 * 0.3 + 0.6 * 4 / 7)


def test_ageing_in_seconds_uses_stamps() -> None:
    # alpha = 2 per second; P7 at t = 0 s, failure at t = 3 s: weights 1/8 and 1.
    est = feed(make(2.0, unit="seconds"), [(6, 7, 0.0), (6, 6, 3.0)])
    assert nominal(est).params["P7"] == pytest.approx(2 / 4 * 0.6 + 2 / 4 * (1 / 8) / (9 / 8))


def test_after_a_drift() -> None:
    # Ten segments without snag, then ten suspected snags; alpha = 2 in observations.
    steps = [(0, 0, i) for i in range(1, 11)] + [(0, 1, i) for i in range(11, 21)]
    aged = nominal(feed(make(2.0), steps)).params["P2"]
    plain = nominal(feed(make(1.0), steps)).params["P2"]
    # Geometric sums: the last ten weigh 2^0 .. 2^-9, all twenty 2^0 .. 2^-19.
    mean_aged = (2 - 2**-9) / (2 - 2**-19)
    assert aged == pytest.approx(2 / 22 * 0.3 + 20 / 22 * mean_aged)
    assert plain == pytest.approx(2 / 22 * 0.3 + 20 / 22 * 0.5)
    assert aged > 0.9 > 0.5 > plain


def direct_formula(c0: float, alpha: float, p0: float, times: list[float], xs: list[int]) -> float:
    k = len(times)
    w = [alpha ** -(times[-1] - t) for t in times]
    return c0 / (c0 + k) * p0 + k / (c0 + k) * sum(wi * x for wi, x in zip(w, xs, strict=True)) / sum(w)


@pytest.mark.parametrize("alpha", [1.0, 1.05, 1.7])
def test_recursive_update_equals_formula_on_stored_history(alpha: float) -> None:
    rng = random.Random(7)
    est = make(alpha, c0=3.0, unit="seconds")
    times: list[float] = []
    dsts: list[int] = []
    t = 0.0
    for _ in range(300):
        t += rng.uniform(0.0, 2.0)
        dst = rng.choice([1, 4, 2])
        times.append(t)
        dsts.append(dst)
        params = est.handle(keys.TRANSITION, transition(1, dst, t))[0][1].belief("nominal").params
    # Stamps are whole nanoseconds on the wire: compare at the times the estimator saw.
    seen = [round(x * 1e9) / 1e9 for x in times]
    assert params["P3"] == pytest.approx(direct_formula(3.0, alpha, 0.3, seen, [d == 1 for d in dsts]),
                                         rel=1e-9)
    assert params["P4"] == pytest.approx(direct_formula(3.0, alpha, 0.6, seen, [d == 4 for d in dsts]),
                                         rel=1e-9)


def test_branches_of_a_state_stay_a_distribution() -> None:
    rng = random.Random(3)
    est = make(1.3, c0=5.0)
    for _ in range(500):
        src = rng.choice(list(INSTANCE.branches))
        dst = rng.choice([b.dst for b in INSTANCE.branches[src]])
        est.handle(keys.TRANSITION, transition(src, dst, mode=rng.choice(SPEED_MODES)))
    for mode in SPEED_MODES:
        for state, belief in est.beliefs[mode].items():
            estimate = belief.estimate(5.0)
            assert sum(estimate) == pytest.approx(1.0, abs=1e-12), (mode, state)
            assert all(0 <= p <= 1 for p in estimate)


def test_posterior_is_prior_pseudo_counts_plus_aged_counts() -> None:
    est = feed(make(2.0), [(5, 4, 1), (5, 7, 2)])
    post = {p.state: p for p in nominal(est).posteriors}[5]
    assert post.targets == (4, 7) and post.params == ("P8", "")
    # c0 * p0 + aged counts: P8 = 2*0.3 + 1/2, complement = 2*0.7 + 1.
    assert post.alpha == pytest.approx((0.6 + 0.5, 1.4 + 1.0))


def test_deterministic_transitions_are_not_evidence() -> None:
    est = make(1.0)
    assert est.handle(keys.TRANSITION, transition(2, 8)) == []
    assert est.handle(keys.TRANSITION, transition(7, 0)) == []
    assert est.ignored == 2 and all(b.count == 0 for mode in SPEED_MODES for b in est.beliefs[mode].values())


def test_first_tick_publishes_the_priors_once() -> None:
    est = make(1.0)
    first = est.tick(5)
    assert len(first) == 1 and first[0][1].seq == 0 and first[0][1].belief("nominal").params["P9"] == 0.5
    assert est.tick(6) == []


def test_snapshot_restore_resumes_identically() -> None:
    steps = [(0, 0, 1.0), (0, 1, 2.5), (1, 4, 3.0), (4, 6, 3.5), (6, 6, 5.0), (6, 7, 6.0)]
    a = make(1.1, unit="seconds")
    feed(a, steps)
    snap = json.loads(json.dumps(a.snapshot()))
    b = make(1.1, unit="seconds")
    b.restore(snap)
    more = [(0, 0, 8.0), (0, 2, 9.0), (6, 7, 11.0)]
    assert feed(a, more) == feed(b, more)


def test_restore_rejects_a_mangled_snapshot() -> None:
    est = make(1.0)
    snap = est.snapshot()
    snap["beliefs"]["compliant"]["s0"]["sums"] = [1.0]
    with pytest.raises(ValueError, match=r"beliefs\.compliant\.s0\.sums"):
        est.restore(snap)


# -- per speed mode: the dressing states (s0, s1) learnt per mode, the others shared -------------


def _posterior(belief: ModeBelief, state: int) -> tuple[float, ...]:
    return {p.state: p for p in belief.posteriors}[state].alpha


def test_the_dressing_states_are_the_ones_learnt_per_mode() -> None:
    # what the tests below take for granted about the shipped instance
    assert INSTANCE.dressing == frozenset({0, 1})
    assert INSTANCE.state_of_param("P2") == 0 and INSTANCE.state_of_param("P7") == 6


def test_a_compliant_step_out_of_s0_changes_only_the_compliant_belief_of_s0() -> None:
    est = make(1.0)
    before = est.tick(0)[0][1]
    assert isinstance(before, Estimate)
    after = feed(est, [(0, 1, 1.0)], mode="compliant")
    # nominal: exactly as before, every parameter, count and posterior
    assert nominal(after) == nominal(before)
    compliant, prior = after.belief("compliant"), before.belief("compliant")
    # compliant s0: one suspected snag in, c0 = 2: P2 = 2/3 * 0.3 + 1/3, P9 = 2/3 * 0.5
    assert compliant.params["P2"] == pytest.approx(2 / 3 * 0.3 + 1 / 3)
    assert compliant.params["P9"] == pytest.approx(2 / 3 * 0.5)
    assert compliant.observations == {**prior.observations, "s0": 1}
    assert _posterior(compliant, 0) == pytest.approx((2 * 0.5, 2 * 0.3 + 1, 2 * 0.2))
    # and nothing else of the compliant belief moved
    assert {p: v for p, v in compliant.params.items() if p not in ("P2", "P9")} == \
        {p: v for p, v in prior.params.items() if p not in ("P2", "P9")}
    assert [p for p in compliant.posteriors if p.state != 0] == [p for p in prior.posteriors if p.state != 0]
    # the estimator's own view agrees with what it published
    assert est.params("compliant") == compliant.params and est.params("nominal") == nominal(before).params


def test_a_step_out_of_s1_is_credited_to_its_mode_too() -> None:
    est = make(1.0)
    after = feed(est, [(1, 4, 1.0), (1, 4, 2.0)], mode="nominal")
    assert nominal(after).params["P4"] == pytest.approx(2 / 4 * 0.6 + 2 / 4)
    assert after.belief("compliant").params["P4"] == 0.6
    assert nominal(after).observations["s1"] == 2 and after.belief("compliant").observations["s1"] == 0


@pytest.mark.parametrize("mode", SPEED_MODES)
def test_a_step_out_of_a_shared_state_changes_every_mode_alike(mode: SpeedMode) -> None:
    est = make(1.0)
    before = est.tick(0)[0][1]
    assert isinstance(before, Estimate)
    after = feed(est, [(6, 7, 1.0), (6, 6, 2.0), (6, 7, 3.0)], mode=mode)  # s6: P7 (autonomous succeeds)
    views = [after.belief(m) for m in SPEED_MODES]
    expected = 2 / 5 * 0.6 + 3 / 5 * 2 / 3
    for view, prior in zip(views, (before.belief(m) for m in SPEED_MODES), strict=True):
        assert view.params["P7"] == pytest.approx(expected)
        assert view.observations["s6"] == 3
        assert _posterior(view, 6) == pytest.approx((2 * 0.6 + 2, 2 * 0.4 + 1))
        assert {p: v for p, v in view.params.items() if p != "P7"} == \
            {p: v for p, v in prior.params.items() if p != "P7"}
    nominal_view, compliant_view = views
    assert nominal_view.params == compliant_view.params
    assert nominal_view.observations == compliant_view.observations
    assert nominal_view.posteriors == compliant_view.posteriors
    # the belief itself is one object for both modes, whichever mode the step carried
    assert est.beliefs["nominal"][6] is est.beliefs["compliant"][6]
    assert est.beliefs["nominal"][0] is not est.beliefs["compliant"][0]


def test_mode_priors_apply_to_their_mode_only() -> None:
    est = make(1.0, mode_priors={"compliant": {"P2": 0.03, "P9": 0.96}})
    first = est.tick(0)[0][1]
    assert isinstance(first, Estimate)
    compliant = first.belief("compliant")
    assert compliant.params["P2"] == 0.03 and compliant.params["P9"] == 0.96
    assert nominal(first).params["P2"] == 0.3 and nominal(first).params["P9"] == 0.5
    # the complement branch (an undetected escalation) takes what the mode's named ones leave
    assert _posterior(compliant, 0) == pytest.approx((2 * 0.96, 2 * 0.03, 2 * 0.01))
    assert _posterior(nominal(first), 0) == pytest.approx((2 * 0.5, 2 * 0.3, 2 * 0.2))
    # every other parameter keeps [estimator] priors in both modes
    for view in first.modes:
        assert {p: v for p, v in view.params.items() if p not in ("P2", "P9")} == \
            {p: v for p, v in PRIORS.items() if p not in ("P2", "P9")}
    # learning in the compliant mode shrinks towards the compliant prior
    after = feed(est, [(0, 0, 1.0)], mode="compliant")
    assert after.belief("compliant").params["P2"] == pytest.approx(2 / 3 * 0.03)
    assert nominal(after).params["P2"] == 0.3


def test_mode_priors_read_from_the_configuration(tmp_path) -> None:
    path = tmp_path / "modes.toml"
    path.write_text("[estimator]\nmode_priors = { compliant = { P2 = 0.05, P9 = 0.9 } }\n")
    cfg = load_config(path)
    assert cfg.estimator.mode_priors == {"compliant": {"P2": 0.05, "P9": 0.9}}
    est = EstimatorLogic("r1", cfg.estimator, INSTANCE)
    assert est.params("compliant")["P2"] == 0.05
    assert est.params("nominal")["P2"] == cfg.estimator.priors["P2"]


@pytest.mark.parametrize("param", ["P7", "P5", "p10"])
def test_mode_priors_of_a_state_learnt_at_every_speed_are_refused(param: str) -> None:
    with pytest.raises(RadrvError, match=rf"estimator\.mode_priors\.compliant\.{param}: .*every speed alike"):
        make(1.0, mode_priors={"compliant": {param: 0.1}})


def test_mode_priors_refuse_an_unknown_parameter_and_a_mode_whose_branches_exceed_one() -> None:
    with pytest.raises(RadrvError, match=r"estimator\.mode_priors\.nominal\.P1: P1 is no parameter"):
        make(1.0, mode_priors={"nominal": {"P1": 0.1}})
    # P9 = 0.8 with the shared P2 = 0.3: s0's branches sum to more than one
    with pytest.raises(RadrvError,
                       match=r"estimator\.mode_priors\.compliant: the branches of dressingProcess \(s0\)"):
        make(1.0, mode_priors={"compliant": {"P9": 0.8}})


def test_state_c0_weighs_the_prior_of_that_state_only() -> None:
    est = make(1.0, c0=2.0, state_c0={"s1": 8.0})
    out = feed(est, [(0, 1, 1.0), (1, 4, 2.0), (6, 7, 3.0)])
    view = nominal(out)
    assert view.params["P2"] == pytest.approx(2 / 3 * 0.3 + 1 / 3)  # s0: c0 = 2
    assert view.params["P4"] == pytest.approx(8 / 9 * 0.6 + 1 / 9)  # s1: its own weight, 8
    assert view.params["P7"] == pytest.approx(2 / 3 * 0.6 + 1 / 3)  # s6: c0 = 2
    assert _posterior(view, 1) == pytest.approx((8 * 0.3, 8 * 0.6 + 1, 8 * 0.1))
    assert _posterior(view, 0) == pytest.approx((2 * 0.5, 2 * 0.3 + 1, 2 * 0.2))
    # in both modes (a state's weight is the state's, not the mode's)
    compliant = feed(est, [(1, 1, 4.0)], mode="compliant").belief("compliant")
    assert compliant.params["P3"] == pytest.approx(8 / 9 * 0.3 + 1 / 9)


def test_state_c0_of_a_state_not_learnt_is_refused(tmp_path) -> None:
    with pytest.raises(RadrvError, match=r"estimator\.state_c0\.s3: no learnt state"):
        make(1.0, state_c0={"s3": 4.0})
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nstate_c0 = { s1 = 0 }\n")
    with pytest.raises(RadrvError, match="state_c0's weights must be positive"):
        load_config(bad)


def test_snapshot_restore_round_trips_both_modes() -> None:
    config = {"mode_priors": {"compliant": {"P2": 0.03, "P9": 0.96}}, "state_c0": {"s0": 5.0}}
    steps = [(0, 0, 1.0, "nominal"), (0, 1, 2.0, "nominal"), (0, 0, 3.0, "compliant"),
             (1, 4, 3.5, "compliant"), (4, 6, 4.0, "compliant"), (6, 6, 5.0, "nominal"),
             (6, 7, 6.0, "compliant"), (1, 1, 7.0, "nominal")]
    a = make(1.1, unit="seconds", **config)
    for src, dst, t, mode in steps:
        last = a.handle(keys.TRANSITION, transition(src, dst, t, mode=mode))
    snap = json.loads(json.dumps(a.snapshot()))
    assert set(snap) == {"seq", "params", "ignored", "nonconforming", "beliefs", "shared"}
    assert set(snap["params"]) == set(snap["beliefs"]) == set(SPEED_MODES)
    assert all(set(snap["beliefs"][m]) == {"s0", "s1"} for m in SPEED_MODES)
    assert set(snap["shared"]) == {"s4", "s5", "s6", "s9"}
    assert snap["beliefs"]["nominal"]["s0"]["count"] == 2 and snap["beliefs"]["compliant"]["s0"]["count"] == 1
    assert snap["shared"]["s6"]["count"] == 2
    assert snap["params"]["compliant"] == last[0][1].belief("compliant").params
    b = make(1.1, unit="seconds", **config)
    b.restore(snap)
    assert b.params("nominal") == a.params("nominal") and b.params("compliant") == a.params("compliant")
    assert b.snapshot() == snap
    # the shared beliefs are one again after the restore: a step in one mode shows in both
    assert b.beliefs["nominal"][6] is b.beliefs["compliant"][6]
    more = [(0, 0, 8.0, "compliant"), (0, 2, 9.0, "nominal"), (6, 7, 11.0, "nominal"),
            (1, 4, 12.0, "compliant")]
    for src, dst, t, mode in more:
        assert a.handle(keys.TRANSITION, transition(src, dst, t, mode=mode)) == \
            b.handle(keys.TRANSITION, transition(src, dst, t, mode=mode))


def test_restore_rejects_a_mangled_shared_belief() -> None:
    est = make(1.0)
    snap = est.snapshot()
    snap["shared"]["s6"]["sums"] = [-1.0, 0.0]
    with pytest.raises(ValueError, match=r"shared\.s6\.sums"):
        est.restore(snap)


def test_config_rejects_alpha_below_one_and_bad_priors(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nalpha = 0.9\n")
    with pytest.raises(RadrvError, match="alpha must be >= 1"):
        load_config(bad)
    # a state's branches summing to more than one: the model instance knows which belong together
    with pytest.raises(RadrvError, match=r"estimator.priors: the branches of dressingProcess \(s0\)"):
        EstimatorLogic("r1", msgspec.convert({"priors": {**PRIORS, "P2": 0.6}}, EstimatorSection), INSTANCE)
    with pytest.raises(RadrvError, match=r"estimator.priors: unknown parameter 'P1'"):
        EstimatorLogic("r1", EstimatorSection(priors={**PRIORS, "P1": 0.4}), INSTANCE)


def test_published_estimates_pass_the_wire_range_checks() -> None:
    # Priors summing to 1 up to the tolerance the configuration allows, and many updates.
    priors = {**PRIORS, "P5": 0.5, "P6": 0.5 + 5e-13}
    est = EstimatorLogic("r1", EstimatorSection(c0=3.0, alpha=1.1, priors=priors), INSTANCE)
    rng = random.Random(5)
    published = est.tick(0)
    for _ in range(200):  # the abort branch is never observed: its prior alone must stay >= 0
        published += est.handle(keys.TRANSITION, transition(4, rng.choice([5, 6])))
    for _, msg in published:
        assert msgspec.json.decode(msgspec.json.encode(msg), type=Estimate) == msg


def test_a_deep_copy_of_a_belief_holds_the_same_state_and_goes_its_own_way() -> None:
    """``replay --check`` tries histories on deep copies of the estimator; a belief copies itself
    (every attribute, so one added later must be added there too)."""
    import copy

    from radrv.services.estimator.bayes import StateBelief

    belief = StateBelief((0.7, 0.2, 0.1))
    for branch, t in ((0, 1.0), (2, 2.5), (0, 4.0)):
        belief.observe(branch, t, 1.01)
    twin = copy.deepcopy(belief)
    assert vars(twin) == vars(belief) and twin.sums is not belief.sums
    twin.observe(1, 5.0, 1.01)
    assert belief.count == 3 and belief.sums[1] == 0.0 and twin.count == 4


def test_a_users_state_c0_replaces_the_shipped_table_whole(tmp_path) -> None:
    """``state_c0 = {}`` means one weight everywhere, not the shipped weights and nothing more."""
    assert load_config().estimator.state_c0 == {"s0": 3.0, "s1": 100.0}
    mine = tmp_path / "mine.toml"
    mine.write_text("[estimator]\nstate_c0 = {}\n")
    assert load_config(mine).estimator.state_c0 == {}
    mine.write_text("[estimator]\nstate_c0 = { s4 = 7.0 }\n")
    assert load_config(mine).estimator.state_c0 == {"s4": 7.0}
