"""Calibration: do the simulated world's per-attempt frequencies match the model's predictions?

The closed loop runs dressing attempts at one speed (the ``fixed`` policy keeps the robot at nominal
speed, ``none`` leaves the controller compliant; the low level's slow-down on each report of
discomfort, which would change the speed and with it the truth within an attempt, is off for the
run: ``pain_slowdown = 1``), and each quantity's observed frequency, with its
99% binomial (Wilson) interval, is set against the model evaluated (a) at the scenario's hidden
truth at that speed and (b) at the estimator's final estimates (the mean over sessions). The model is
the one the verifier checks (by default the runtime's instance, ``rad_snag_runtime.pm``) with the
[model] trajectory length and retry budget the world runs;
the mitigation choice (the decision parameters, P5 and P6) is the policy's: always the one
mitigation it uses. The states the quantities are about are the observation file's roles.

Per attempt, from a fresh start until the robot is home: ``abort`` ``P[s!=9 U s=8]``, ``escalation``
(undetected) ``P[s!=9 U s=2]``, ``completion`` ``P[s!=9 U s=3]``; per snag the robot stopped at,
``mitigation_success`` ``P[s!=9 U s=7] / P[s!=9 U s=4]``, the verifier's what-if ratio.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import msgspec
from radrv.errors import RadrvError
from radrv.services.pipeline import Pipeline

Z99 = 2.5758293035489004
PER_ATTEMPT = {"abort": "abort", "escalation": "escalation", "completion": "complete"}  # quantity: role
QUANTITIES = (*PER_ATTEMPT, "mitigation_success")


def wilson(k: int, n: int, z: float = Z99) -> list[float]:
    """The Wilson score interval of a binomial proportion ``k / n``."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


@functools.cache
def _model(path: str, text: str) -> tuple[Any, tuple[Any, ...]]:
    """The model and the queries, parsed once (calibration evaluates a point per session)."""
    from radrv.prism import load_model, parse_properties

    model = load_model(path)
    return model, tuple(parse_properties(text, None, model))


def _queries(pipeline: Pipeline) -> str:
    """Per attempt (until home): reaching each outcome's state, the mitigated and the decision state."""
    inst = pipeline.instance
    v, roles = inst.variable, inst.roles
    targets = [*(roles[role] for role in PER_ATTEMPT.values()), roles["mitigated"], roles["decision"]]
    return "".join(f"P=? [ {v}!={roles['home']} U {v}={target} ];" for target in targets)


def predictions(pipeline: Pipeline, point: Mapping[str, float]) -> dict[str, float]:
    """Every quantity of the model instance the world runs, at ``point`` (all nine parameters)."""
    from radrv.check.engine import Checker
    from radrv.check.linear import Floating
    from radrv.prism import build_dtmc

    cfg = pipeline.cfg
    model, queries = _model(str(pipeline.instance.model), _queries(pipeline))
    exact = {k: Fraction(str(v)) for k, v in point.items()}
    checker = Checker(build_dtmc(model, {**cfg.compile_constants(), **exact}), Floating())
    *attempt, mitigated, snag = (float(checker.check(q).value) for q in queries)
    out = dict(zip(PER_ATTEMPT, attempt, strict=True))
    # every path to a mitigation passes the decision, whose first visit in an attempt starts a fresh
    # snag, and each snag starts the same way: the ratio is the success per snag
    out["mitigation_success"] = mitigated / snag if snag else math.nan  # no snag, ever
    return out


def calibrate(pipeline: Pipeline, attempts: int, seed: int, workers: int = 1) -> dict[str, Any]:
    """``radrv evaluate --calibration``'s summary: sessions of ``pipeline``'s scenario, world seeds
    ``seed``, ``seed + 1``, ..., until ``attempts`` dressing attempts are over. Sessions run in
    rounds on ``workers`` processes; those past the point where the attempts are reached are
    dropped, so the result is the sequential one."""
    from radrv.services.controller.scenario import model_params
    from radrv.services.parallel import map_sessions

    policy = pipeline.options.policy or pipeline.cfg.adapter.policy
    if policy == "adaptive":
        raise RadrvError("--calibration needs one speed throughout: --policy fixed (nominal speed) or "
                         "none (compliant); the adaptive policy switches between them")
    sim, scenario = pipeline.cfg.simulation, pipeline.scenario
    if scenario.drift:
        raise RadrvError(f"scenario {scenario.name} drifts: its truth is not one point to predict at")
    if sim.pain_slowdown != 1.0:  # one speed throughout: reports of discomfort do not slow it down
        steady = msgspec.structs.replace(sim, pain_slowdown=1.0)
        pipeline = Pipeline(msgspec.structs.replace(pipeline.cfg, simulation=steady), pipeline.options,
                            pipeline.log)
    mode, speed = ("nominal", 1.0) if policy == "fixed" else ("compliant", sim.compliant_speed)
    choice = "autonomous" if policy == "fixed" else sim.default_mitigation
    hri, autonomous = pipeline.instance.decision
    decision = {hri: 1.0, autonomous: 0.0} if choice == "hri" else {hri: 0.0, autonomous: 1.0}

    def one(s: int) -> tuple[list[Any], dict[str, float]]:
        loop = pipeline.closed_loop("eval", s)
        done = loop.run(scenario.episodes)
        # the estimate at the speed the run dressed at (the other mode's dressing states learnt nothing)
        return done, predictions(pipeline, {**loop.estimator.params(mode), **decision})

    records: list[Any] = []
    estimates: list[dict[str, float]] = []
    session = seed
    while len(records) < attempts:
        wanted = max(1, -(-(attempts - len(records)) // scenario.episodes))  # if every attempt finishes
        batch = map_sessions(one, range(session, session + wanted), workers)
        for done, predicted in batch:
            if len(records) >= attempts:
                break
            records += done
            estimates.append(predicted)
            session += 1
    hidden = model_params(scenario.truth, speed, scenario.speed_exponent)
    truth = predictions(pipeline, {**hidden, **decision})
    counts = {"abort": sum(r.outcome == "abort" for r in records),
              "escalation": sum(r.escalated for r in records),
              "completion": sum(r.outcome == "complete" for r in records),
              "mitigation_success": sum(r.freed for r in records)}
    trials = {q: len(records) for q in PER_ATTEMPT} | {"mitigation_success": sum(r.snags for r in records)}
    rows = [{"quantity": q, "mode": mode, "n": trials[q],
             "observed": counts[q] / trials[q] if trials[q] else None, "ci99": wilson(counts[q], trials[q]),
             "predicted_truth": truth[q], "predicted_estimate": sum(e[q] for e in estimates) / len(estimates)}
            for q in QUANTITIES]
    return {"scenario": scenario.name, "policy": policy, "seed": seed, "attempts": len(records),
            "sessions": session - seed, "calibration": rows}
