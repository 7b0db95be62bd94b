"""Calibration: do the simulated world's per-attempt frequencies match the model's predictions?

The closed loop runs dressing attempts at one speed (the ``fixed`` policy keeps the robot at nominal
speed, ``none`` leaves the controller compliant; the low level's slow-down on each report of
discomfort, which would change the speed and with it the truth within an attempt, is off for the
run: ``pain_slowdown = 1``), and each quantity's observed frequency, with its
99% binomial (Wilson) interval, is set against the model evaluated (a) at the scenario's hidden
truth at that speed and (b) at the estimator's final estimates (the mean over sessions). The model is
the one the verifier checks (by default the runtime's instance, ``rad_snag_runtime.pm``) with the
[model] trajectory length and retry budget the world runs;
the mitigation choice (P5, P6) is the policy's: always the one mitigation it uses.

Per attempt, from a fresh start until the robot is home: ``abort`` ``P[s!=9 U s=8]``, ``escalation``
(undetected) ``P[s!=9 U s=2]``, ``completion`` ``P[s!=9 U s=3]``; per snag the robot stopped at,
``mitigation_success`` ``P[s!=8 U s=7]`` from the decision state with no attempt used.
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
PER_ATTEMPT = {"abort": "s=8", "escalation": "s=2", "completion": "s=3"}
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
def _model(path: str) -> tuple[Any, tuple[Any, ...]]:
    """The model and the four queries, parsed once (calibration evaluates a point per session)."""
    from radrv.prism import load_model, parse_properties

    model = load_model(path)
    text = "".join(f"P=? [ s!=9 U {target} ];" for target in PER_ATTEMPT.values()) + "P=? [ s!=8 U s=7 ];"
    return model, tuple(parse_properties(text, None, model))


def predictions(pipeline: Pipeline, point: Mapping[str, float]) -> dict[str, float]:
    """Every quantity of the model instance the world runs, at ``point`` (all nine parameters)."""
    from radrv.check.engine import Checker
    from radrv.check.linear import Floating
    from radrv.prism import build_dtmc
    from radrv.prism.ast import ProbQuery
    from radrv.runtime.artifact_source import properties_by_role, settings_from

    cfg = pipeline.cfg
    verified = settings_from(cfg, properties_by_role(cfg.verifier)["requirements"]).model
    model, (*attempt, mitigation) = _model(str(verified))
    constants = cfg.compile_constants()
    exact = {k: Fraction(str(v)) for k, v in point.items()}
    dtmc = build_dtmc(model, {**constants, **exact})
    checker = Checker(dtmc, Floating())
    out = {name: float(checker.check(prop).value) for name, prop in zip(PER_ATTEMPT, attempt, strict=True)}
    s, t = dtmc.variables.index("s"), dtmc.variables.index("t")
    at_snag = next((k for k, v in enumerate(dtmc.states) if v[s] == 4 and v[t] == 0), None)
    assert isinstance(mitigation.expr, ProbQuery)
    values = checker.values(mitigation.expr)
    out["mitigation_success"] = math.nan if at_snag is None else float(values[at_snag])  # no snag, ever
    return out


def calibrate(pipeline: Pipeline, attempts: int, seed: int) -> dict[str, Any]:
    """``radrv evaluate --calibration``'s summary: sessions of ``pipeline``'s scenario, world seeds
    ``seed``, ``seed + 1``, ..., until ``attempts`` dressing attempts are over."""
    from radrv.services.controller.scenario import model_params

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
    decision = {"P5": 1.0, "P6": 0.0} if choice == "hri" else {"P5": 0.0, "P6": 1.0}
    records: list[Any] = []
    estimates: list[dict[str, float]] = []
    session = seed
    while len(records) < attempts:
        loop = pipeline.closed_loop("eval", session)
        records += loop.run(scenario.episodes)
        estimates.append(predictions(pipeline, {**loop.estimator.params(), **decision}))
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
