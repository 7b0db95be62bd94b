"""End to end over real Zenoh sockets on loopback: router, five service processes, snag_prone world.

The world is snag_prone with one change: compliant speed does not lower the snag rate
(``speed_exponent = 0``). The live loop's timing decides how long the robot runs compliant, and with
the shipped exponent a short session can see a single detected snag (about 1 run in 20), too few to
check the snag branches; with it, a detected snag is expected in a quarter of the segments.

One session (``radrv demo``'s machinery, on a free port) is watched on ``rad/**``, once as it is and
once with the robot speaking ROS 2 (rmw_zenoh) through the bridge (``--ros``: every robot-side
message passes through CDR, attachments and the bridge); then:
- the estimates converge to the hidden probabilities, within a tolerance derived from the
  observation counts (binomial standard error plus the prior's known pull);
- the verifier's values are ``radrv eval``'s on the same estimates (the CLI, on the same artifact);
- the adapter goes compliant when a nominal guard does not hold (its bound violated, or held with
  too low a posterior probability) and picks a mitigation at snags, each command naming the
  property, its value and bound.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for the end-to-end session")

from radrv import load_artifact
from radrv.cli.demo import DemoOptions, DemoResult, run_session
from radrv.runtime.config import load_config
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import (
    SPEED_MODES,
    Command,
    ControllerState,
    Estimate,
    Transition,
    VerdictSet,
)
from radrv.services.controller.scenario import load_scenario, snag_rate

SCENARIO = Path(__file__).parent / "data" / "snag_prone_steady.toml"
C0 = 2.0  # a weak prior, so a short session says something; no ageing: every observation weighs 1
Z = 3.5  # per-parameter tolerance in standard errors (up to 7 parameters checked: < 0.4 % false alarm)


@pytest.fixture(scope="module", params=[False, True], ids=["plain", "ros"])
def session(tmp_path_factory: pytest.TempPathFactory,
            request: pytest.FixtureRequest) -> tuple[DemoResult, Path]:
    tmp = tmp_path_factory.mktemp("e2e")
    config = tmp / "radrv.toml"
    # every state's prior weighs C0 (the shipped per-state weights replaced: a table merges key by key)
    # no aborts on severe verdicts: with so weak a prior the snag-prone world's escalation cost soon
    # exceeds the abort's, and every snag would be aborted rather than mitigated
    config.write_text(f'[estimator]\nc0 = {C0}\nalpha = 1.0\nstate_c0 = {{ s0 = {C0}, s1 = {C0} }}\n\n'
                      f'[verifier]\ncache_dir = "{tmp / "cache"}"\n\n[adapter]\nabort_margins = {{}}\n')
    opts = DemoOptions(episodes=12, speedup=15.0, scenario=str(SCENARIO), seed=7, config=str(config),
                       timeout_s=50.0, keep_messages=True, ros=request.param)
    result = run_session(opts)
    assert result.dead == [] and result.finished, f"session failed; logs in {result.log_dir}"
    return result, tmp


def messages(result: DemoResult, cls: type) -> list[Any]:
    return [m for _, m in result.watcher.robots["r1"].messages if isinstance(m, cls)]


def segment_truths(result: DemoResult) -> list[tuple[str, dict[str, float]]]:
    """The speed mode each observed s0 branch is credited to, and its hidden probabilities at the
    speed its segment started with.

    A segment starts at the previous transition; the world draws its snag with the speed then in
    force (the last ControllerState of a moving robot), so the truth may differ between nominal and
    compliant segments; each mode's estimate learns from the segments credited to it.
    """
    truth = load_scenario(str(SCENARIO)).truth
    exponent = load_scenario(str(SCENARIO)).speed_exponent
    states = messages(result, ControllerState)
    moving = sorted((m.stamp_ns, m.speed_scale) for m in states if m.speed_scale > 0)
    transitions = sorted(messages(result, Transition), key=lambda t: t.seq)
    out = []
    for i, t in enumerate(transitions):
        if t.src != 0 or t.dst not in (0, 1, 2):
            continue
        start = transitions[i - 1].stamp_ns if i else moving[0][0]
        speed = [s for stamp, s in moving if stamp <= start][-1]
        snag = snag_rate(truth, speed, exponent)
        out.append((t.mode, {"P9": 1 - snag, "P2": snag * truth.detectable}))
    return out


def check(name: str, estimate: float, truths: list[float], prior: float) -> None:
    """|estimate - target| within the prior's pull plus Z binomial standard errors."""
    k = len(truths)
    target = sum(truths) / k
    se = math.sqrt(sum(p * (1 - p) for p in truths)) / k
    pull = C0 / (C0 + k) * abs(prior - target)
    tolerance = pull + Z * se * k / (C0 + k)
    assert abs(estimate - target) <= tolerance, \
        f"{name}: {estimate:.3f} vs truth {target:.3f} ± {tolerance:.3f} ({k} observations)"


def test_estimates_converge_to_the_hidden_probabilities(session: tuple[DemoResult, Path]) -> None:
    result, _ = session
    final = messages(result, Estimate)[-1]
    priors = load_config().estimator.priors
    per_segment = segment_truths(result)
    transitions = messages(result, Transition)
    # the estimator counted every observed branch the observer published: nothing lost on the way,
    # a dressing state's in the mode the step began in, the others' in every mode alike
    instance = instance_of(load_config())
    branches = instance.branches
    for state in branches:
        for belief in final.modes:
            seen = sum(1 for t in transitions if t.src == state and t.dst in {b.dst for b in branches[state]}
                       and (t.mode == belief.mode or state not in instance.dressing))
            assert belief.observations[f"s{state}"] == seen, (state, belief.mode)
    assert len(per_segment) == sum(b.observations["s0"] for b in final.modes) >= 20
    for belief in final.modes:
        segments = [t for mode, t in per_segment if mode == belief.mode]
        if segments:
            for p in ("P9", "P2"):
                check(f"{p} {belief.mode}", belief.params[p], [t[p] for t in segments], priors[p])
    truth = load_scenario(str(SCENARIO)).truth
    fixed = {"P3": (1, truth.monitor_stay), "P4": (1, truth.confirm), "P8": (5, 1 - truth.hri_success),
             "P7": (6, truth.autonomous_success), "p10": (9, truth.stay_home)}
    checked = 0
    for p, (state, value) in fixed.items():
        for belief in final.modes:  # speed_exponent = 0: the same truth at every speed
            k = belief.observations[f"s{state}"]
            if k >= 4:
                check(f"{p} {belief.mode}", belief.params[p], [value] * k, priors[p])
                checked += 1
    assert checked >= 2, f"too few snags to check the snag branches: {final.modes}"


def test_verifier_values_are_radrv_evals(session: tuple[DemoResult, Path]) -> None:
    result, tmp = session
    [path] = [p for p in (tmp / "cache").glob("*.artifact.json")
              if any(prop.name == "H1" for prop in load_artifact(p).properties)]
    artifact = load_artifact(path)
    estimates = {e.seq: e for e in messages(result, Estimate)}
    verdict_sets = messages(result, VerdictSet)
    assert len(verdict_sets) >= 10
    for vs in verdict_sets:
        assert {v.mode for v in vs.verdicts} == set(SPEED_MODES)
        for mode in SPEED_MODES:  # each mode's verdicts at that mode's estimate
            expected = artifact.evaluate(estimates[vs.estimate_seq].belief(mode).params)
            for v in vs.at(mode).values():
                assert v.value == (expected[v.name] if math.isfinite(expected[v.name]) else None)
    last = verdict_sets[-1]
    for mode in SPEED_MODES:
        params = estimates[last.estimate_seq].belief(mode).params
        point = ",".join(f"{k}={v!r}" for k, v in params.items())
        done = subprocess.run([sys.executable, "-m", "radrv.cli", "eval", str(path), "--set", point,
                               "--json"], capture_output=True, text=True, timeout=60, check=True)
        cli = {r["name"]: r for r in json.loads(done.stdout)["properties"]}
        for v in last.at(mode).values():
            assert v.value == pytest.approx(cli[v.name]["value"], rel=1e-12, abs=1e-15)
            assert v.satisfied == cli[v.name]["satisfied"]


def test_adapter_goes_compliant_on_violated_bounds_and_mitigates(session: tuple[DemoResult, Path]) -> None:
    result, _ = session
    robot = result.watcher.robots["r1"]
    commands = messages(result, Command)
    delta = load_config().adapter.delta
    failing: dict[str, Any] = {}
    compliant_checked = False
    for _, msg in robot.messages:
        if isinstance(msg, VerdictSet):
            # the nominal speed's guards that do not hold: violated at the estimate, or held with a
            # posterior probability below 1 - delta
            failing = {v.name: v for v in msg.at("nominal").values() if v.bound is not None and (
                v.satisfied is False or (v.confidence is not None and v.confidence < 1 - delta))}
        elif isinstance(msg, Command) and msg.action == "compliant" and msg.property in failing:
            v = failing[msg.property]
            assert msg.property in msg.reason and f"{v.bound:.3g}" in msg.reason
            assert msg.value is not None and msg.bound == v.bound
            compliant_checked = True
    assert compliant_checked, "no compliant command caused by a nominal guard that does not hold"
    assert any(c.speed_scale < 1 for c in commands if c.action == "compliant")
    mitigations = [c for c in commands if c.action in ("hri", "autonomous")]
    assert mitigations, "no mitigation command at a snag"
    # each names the what-if it was chosen by (the default before any: no property)
    assert all(c.property.startswith("mitigation_success") for c in mitigations if c.property)
    assert any(c.property for c in mitigations)
