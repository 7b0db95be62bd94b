"""The runtime's instance of the paper's model (``rad_snag_runtime.pm``): its three changes [R1]-[R3]
against the appendix, each on a hand-computed case where the two models must differ."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from radrv.check.engine import Checker
from radrv.errors import RadrvError
from radrv.param.compile import compile_model
from radrv.prism import build_dtmc, load_model, parse_properties
from radrv.runtime.artifact_source import shipped

PAPER, RUNTIME = shipped("rad_snag.pm"), shipped("rad_snag_runtime.pm")
COSTS = {"C_S2": 10, "C_S8": 5, "R_S7": 10, "BASE_REWARD_S3": 20}


def value(path, text: str, **constants: int | Fraction) -> Fraction | float:
    model = load_model(str(path))
    [prop] = parse_properties(text, None, model)
    return Checker(build_dtmc(model, {**COSTS, **constants})).check(prop).value


def test_r1_a_trajectory_longer_than_the_retry_budget_builds() -> None:
    """The world runs 8 segments with 3 autonomous attempts; the appendix's time_step range refuses."""
    point = {"P2": Fraction(1, 20), "P3": Fraction(3, 10), "P4": Fraction(1, 2), "P5": Fraction(1, 5),
             "P6": Fraction(7, 10), "P7": Fraction(1, 3), "P8": Fraction(1, 5), "P9": Fraction(9, 10),
             "p10": Fraction(3, 10), "MAX_TIME_TRAJECTORY": 8, "MAX_TIME": 3}
    with pytest.raises(RadrvError, match=r"time_step=4, outside its range \[0\.\.3\]"):
        value(PAPER, "P=? [F s=3]", **point)
    assert value(RUNTIME, "P=? [F s=3]", **point) == 1
    # with no snag at all, completion takes exactly MAX_TIME_TRAJECTORY steps and one more
    calm = {**point, "P9": Fraction(1), "P2": Fraction(0)}
    assert value(RUNTIME, "P=? [F<=8 s=3]", **calm) == 0 and value(RUNTIME, "P=? [F<=9 s=3]", **calm) == 1


def test_r2_a_mitigated_snag_resumes_the_trajectory() -> None:
    """A snag suspected in every segment, confirmed in the next and always freed autonomously: the
    appendix restarts the trajectory after each (it never completes, infinite reward); the
    runtime's instance resumes it: MAX_TIME_TRAJECTORY - 1 mitigations (a snag suspected in the
    last segment is still caught when the trajectory completes), then completion."""
    always = {"P9": Fraction(0), "P2": Fraction(1), "P3": Fraction(0), "P4": Fraction(1), "P5": Fraction(0),
              "P6": Fraction(1), "P7": Fraction(1), "P8": Fraction(0), "p10": Fraction(0), "MAX_TIME": 2}
    reward = 'R{"reward_s7"}=? [F s=3]'
    for steps in (1, 2, 5):
        assert value(RUNTIME, reward, MAX_TIME_TRAJECTORY=steps, **always) == 10 * (steps - 1)
    assert math.isinf(value(PAPER, reward, MAX_TIME_TRAJECTORY=2, **always))


def test_r3_the_retry_budget_is_per_snag() -> None:
    """One snag per attempt (two segments: suspected in the first, confirmed in the second), freed
    only autonomously, each autonomous attempt succeeding with 1/2 and MAX_TIME = 2:
    a snag is freed with 3/4, else the attempt aborts and the next one starts. Per snag, the
    aborts before completion are geometric: E = (1/4) / (3/4) = 1/3, cost C_S8 / 3. In the appendix
    the budget is spent after the first abort: every later snag aborts at once, never completing."""
    snag = {"P9": Fraction(0), "P2": Fraction(1), "P3": Fraction(0), "P4": Fraction(1), "P5": Fraction(0),
            "P6": Fraction(1), "P7": Fraction(1, 2), "P8": Fraction(0), "p10": Fraction(0),
            "MAX_TIME_TRAJECTORY": 2, "MAX_TIME": 2}
    cost = 'R{"cost_s8"}=? [F s=3]'
    assert value(RUNTIME, cost, **snag) == Fraction(5, 3)
    assert value(RUNTIME, "P=? [s!=9 U s=8]", **snag) == Fraction(1, 4)  # per attempt
    assert math.isinf(value(PAPER, cost, **snag))


def test_r4_every_attempt_starts_afresh_after_a_completion_too() -> None:
    """The appendix's first completion repeats forever (trajectory_complete is never reset), so
    aborting is only possible before it; the runtime's instance dresses again and again, so over
    the session every abort with a positive chance per attempt happens, and an attempt is judged
    up to the move home instead."""
    calm = {"P9": Fraction(1, 2), "P2": Fraction(1, 4), "P3": Fraction(0), "P4": Fraction(1, 2),
            "P5": Fraction(0), "P6": Fraction(1), "P7": Fraction(1), "P8": Fraction(0), "p10": Fraction(0),
            "MAX_TIME_TRAJECTORY": 1, "MAX_TIME": 2}
    # one segment: no snag (1/2) completes, a suspected one cannot confirm in time (1/4) completes,
    # the rest (1/4) escalates and aborts
    assert value(PAPER, "P=? [F s=8]", **calm) == Fraction(1, 4)  # once completed, it never aborts
    assert value(RUNTIME, "P=? [F s=8]", **calm) == 1
    assert value(RUNTIME, "P=? [s!=9 U s=8]", **calm) == Fraction(1, 4)
    assert value(RUNTIME, 'R{"reward_s3"}=? [F s=8]', **calm) == 20 * 3  # completions before the abort


def test_closed_forms_of_the_runtime_instance_equal_the_checker() -> None:
    """The parametric engine on the new model at the world's trajectory length, at random points."""
    import random

    model = load_model(str(RUNTIME))
    text = 'P=? [F s=8]; P=? [F s=2]; R{"cost_s2"}=? [F s=9]; P=? [F<=10 s=3];'
    props = parse_properties(text, None, model)
    region = {p: (Fraction(1, 100), Fraction(45, 100)) for p in ("P2", "P3", "P4", "P5", "P6")}
    region |= {p: (Fraction(1, 100), Fraction(99, 100)) for p in ("P7", "P8", "p10")}
    region["P9"] = (Fraction(1, 100), Fraction(5, 10))
    constants = {**COSTS, "MAX_TIME_TRAJECTORY": 8, "MAX_TIME": 3}
    artifact, _ = compile_model(model, props, region, constants, build=build_dtmc)
    rng = random.Random(9)
    for _ in range(2):
        point = {n: lo + (hi - lo) * Fraction(rng.randint(1, 999), 1000) for n, (lo, hi) in region.items()}
        exact = artifact.exact(point)
        checker = Checker(build_dtmc(model, {**constants, **point}))
        for prop, info in zip(props, artifact.properties, strict=True):
            assert exact[info.key] == checker.check(prop).value, prop.text


def test_the_models_folder_is_what_the_package_ships() -> None:
    """``models/`` is the readable copy of ``radrv/data/models``: the two must not drift apart."""
    from pathlib import Path

    here = Path(__file__).resolve().parents[1] / "models"
    files = sorted(p.name for p in here.iterdir())
    assert "rad_snag_runtime.pm" in files
    assert all((here / f).read_bytes() == shipped(f).read_bytes() for f in files), files
