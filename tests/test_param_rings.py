"""Closed forms of the ring benchmarks (Herman's and Israeli-Jalfon's self-stabilisation) against
Storm's exact numeric check: at three seeded random points, the compiled rational function's
exact value equals the value Storm computes on the chain instantiated there.

These are the cases that need lumping (hermanP9 is 513 states, 20,196 transitions; Storm's
parametric engine does not finish it), so they check that the quotient keeps the value."""

from __future__ import annotations

import random
from fractions import Fraction
from pathlib import Path

import pytest
from radrv.param.compile import compile_model
from radrv.prism import build_dtmc, load_model, parse_properties
from test_check_storm import storm_results

DATA = Path(__file__).parent / "data"

CASES = [
    # Storm's exact solve of the instantiated hermanP9 takes some 200 s per point: slow
    pytest.param(
        DATA / "hermanP9.pm", ["p"], 'R{"steps"}=? [F "stable"]', marks=pytest.mark.slow, id="hermanP9"
    ),
    pytest.param(DATA / "hermanP7.pm", ["p"], 'R{"steps"}=? [F "stable"]', id="hermanP7"),
    pytest.param(DATA / "ij5.pm", ["x1", "x2", "x3", "x4", "x5"], 'P=? [F "stable"]', id="ij5"),
]


@pytest.mark.filterwarnings("ignore:.*deadlock state")
@pytest.mark.parametrize(("path", "params", "text"), CASES)
def test_closed_form_equals_storms_numeric_value(path: Path, params: list[str], text: str) -> None:
    model = load_model(str(path))
    props = parse_properties(text + ";", None, model)
    _, (result,) = compile_model(model, props, dict.fromkeys(params), {}, build=build_dtmc)
    rng = random.Random(15)
    for _ in range(3):
        point = {n: Fraction(rng.randint(1, 999), 1000) for n in params}
        constants = ",".join(f"{n}={float(v)}" for n, v in point.items())  # k/1000 prints exactly
        _, _, (expected,) = storm_results(path, constants, [text])
        assert result.value.evaluate(point) == expected, point
