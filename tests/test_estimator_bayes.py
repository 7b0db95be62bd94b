"""The estimator against hand-computed cases of the paper's formula and a direct evaluation of it."""

from __future__ import annotations

import json
import random

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import EstimatorSection, load_config
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import Estimate, Transition
from radrv.services.estimator.bayes import EstimatorLogic

PRIORS = {"P2": 0.3, "P3": 0.3, "P4": 0.6, "P5": 0.5, "P6": 0.45, "P7": 0.6, "P8": 0.3, "P9": 0.5,
          "p10": 0.5}

INSTANCE = instance_of(load_config())


def transition(src: int, dst: int, stamp_s: float = 0.0, seq: int = 0) -> Transition:
    return Transition(robot="r1", stamp_ns=round(stamp_s * 1e9), seq=seq, src=src, dst=dst,
                      src_name="", dst_name="", cause="test")


def feed(est: EstimatorLogic, steps: list[tuple[int, int, float]]) -> Estimate:
    out = []
    for src, dst, t in steps:
        out = est.handle(keys.TRANSITION, transition(src, dst, t))
    assert len(out) == 1 and out[0][0] == keys.ESTIMATE
    msg = out[0][1]
    assert isinstance(msg, Estimate)
    return msg


def make(alpha: float, c0: float = 2.0, unit: str = "observations") -> EstimatorLogic:
    return EstimatorLogic("r1", EstimatorSection(c0=c0, alpha=alpha, time_unit=unit, priors=PRIORS), INSTANCE)


def test_no_ageing_hand_computed() -> None:
    # s0: P9, P9, P2 with c0 = 2, alpha = 1: mean(P9) = 2/3, mean(P2) = 1/3, k = 3.
    est = feed(make(1.0), [(0, 0, 1), (0, 0, 2), (0, 1, 3)])
    assert est.params["P9"] == pytest.approx(2 / 5 * 0.5 + 3 / 5 * 2 / 3)  # 0.6
    assert est.params["P2"] == pytest.approx(2 / 5 * 0.3 + 3 / 5 * 1 / 3)  # 0.32
    assert est.observations["s0"] == 3 and est.observations["s1"] == 0
    assert est.params["P3"] == 0.3  # untouched states keep their prior


def test_ageing_hand_computed() -> None:
    # alpha = 2, times 1, 2, 3: weights 1/4, 1/2, 1; W = 7/4, sum(P9) = 3/4, sum(P2) = 1.
    est = feed(make(2.0), [(0, 0, 1), (0, 0, 2), (0, 1, 3)])
    assert est.params["P9"] == pytest.approx(0.4 * 0.5 + 0.6 * 3 / 7)
    assert est.params["P2"] == pytest.approx(0.4 * 0.3 + 0.6 * 4 / 7)


def test_ageing_in_seconds_uses_stamps() -> None:
    # alpha = 2 per second; P7 at t = 0 s, failure at t = 3 s: weights 1/8 and 1.
    est = feed(make(2.0, unit="seconds"), [(6, 7, 0.0), (6, 6, 3.0)])
    assert est.params["P7"] == pytest.approx(2 / 4 * 0.6 + 2 / 4 * (1 / 8) / (9 / 8))


def test_after_a_drift() -> None:
    # Ten segments without snag, then ten suspected snags; alpha = 2 in observations.
    steps = [(0, 0, i) for i in range(1, 11)] + [(0, 1, i) for i in range(11, 21)]
    aged = feed(make(2.0), steps).params["P2"]
    plain = feed(make(1.0), steps).params["P2"]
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
        params = est.handle(keys.TRANSITION, transition(1, dst, t))[0][1].params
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
        est.handle(keys.TRANSITION, transition(src, dst))
    for state, belief in est.beliefs.items():
        estimate = belief.estimate(5.0)
        assert sum(estimate) == pytest.approx(1.0, abs=1e-12), state
        assert all(0 <= p <= 1 for p in estimate)


def test_posterior_is_prior_pseudo_counts_plus_aged_counts() -> None:
    est = feed(make(2.0), [(5, 4, 1), (5, 7, 2)])
    post = {p.state: p for p in est.posteriors}[5]
    assert post.targets == (4, 7) and post.params == ("P8", "")
    # c0 * p0 + aged counts: P8 = 2*0.3 + 1/2, complement = 2*0.7 + 1.
    assert post.alpha == pytest.approx((0.6 + 0.5, 1.4 + 1.0))


def test_deterministic_transitions_are_not_evidence() -> None:
    est = make(1.0)
    assert est.handle(keys.TRANSITION, transition(2, 8)) == []
    assert est.handle(keys.TRANSITION, transition(7, 0)) == []
    assert est.ignored == 2 and all(b.count == 0 for b in est.beliefs.values())


def test_first_tick_publishes_the_priors_once() -> None:
    est = make(1.0)
    first = est.tick(5)
    assert len(first) == 1 and first[0][1].seq == 0 and first[0][1].params["P9"] == 0.5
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
    snap["beliefs"]["s0"]["sums"] = [1.0]
    with pytest.raises(ValueError, match=r"beliefs\.s0\.sums"):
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
