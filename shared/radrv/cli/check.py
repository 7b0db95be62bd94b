"""``radrv check MODEL PROPS``: build a PRISM DTMC and check its properties in the initial state."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from fractions import Fraction
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from radrv.check.engine import Outcome
    from radrv.check.linear import Arithmetic

DESCRIPTION = """\
Build the reachable state space of a PRISM DTMC and check PCTL properties in its initial state:
P=? [φ1 U φ2], F, G, bounded U<=k / F<=k / G<=k, R{"r"}=? [F φ], R=? [C<=k], bounds P~b / R~r
(true/false plus the value), and arithmetic over queries. Probabilities of 0 and 1 are fixed by
graph search first (as PRISM and Storm do); the rest is solved exactly in rational arithmetic, or
with --float in floating point. Expected rewards of states that do not reach the target almost
surely are reported as inf. With several initial states, values are those of the first one and a
bound holds when it holds in all of them.
"""

DEFAULT_TOLERANCE = 1e-10

EPILOG = """\
examples:
  radrv check model.pm model.props --const 'N=16,MAX=2,pL=0.9'
  radrv check model.pm model.props --float --tolerance 1e-12 --json
  radrv check model.pm model.props --property reach_goal --property 3

exit status: 0 on success; 2 on a usage, parse or semantic error (printed as file:line:col: message).
"""


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    from radrv.cli.prism_args import add_inputs, add_outputs

    add_inputs(parser, DESCRIPTION, EPILOG, "values of undefined constants, in PRISM's syntax")
    parser.add_argument(
        "--float",
        action="store_true",
        help="floating point instead of exact rationals: dense LU per strongly connected block of "
        "up to 2500 states, Jacobi iteration beyond",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        help="with --float: stop Jacobi iteration when the error left, estimated from how fast "
        "successive steps shrink, is at most this times max(1, largest value) "
        f"(default: {DEFAULT_TOLERANCE:g})",
    )
    add_outputs(parser, "check")


class StderrProgress:
    """Progress lines on stderr, at most one a second and only once a job has run for a second."""

    def __init__(self) -> None:
        self.started = self.last = time.monotonic()
        self.live = sys.stderr.isatty()
        self.shown = False

    def __call__(self, phase: str, done: int, total: int = 0) -> None:
        now = time.monotonic()
        if now - self.started < 1.0 or now - self.last < 1.0:
            return
        self.last = now
        text = f"{phase}: {done}/{total}" if total else f"{phase}: {done}"
        sys.stderr.write(f"\r\033[K{text}" if self.live else f"{text}\n")
        sys.stderr.flush()
        self.shown = True

    def clear(self) -> None:
        if self.shown and self.live:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


def _decimal(value: Fraction | float | int) -> str:
    if isinstance(value, float):
        return str(value) if math.isinf(value) else repr(value)
    try:
        return repr(float(value))
    except OverflowError:  # an exact value beyond float range (a huge reward): 17 digits of it
        from decimal import Decimal

        return format(Decimal(value.numerator) / Decimal(value.denominator), ".17g")


def _show(value: Fraction | float | int) -> str:
    if isinstance(value, Fraction) and value.denominator != 1:
        return f"{value.numerator}/{value.denominator} ≈ {_decimal(value)}"
    return _decimal(value) if isinstance(value, float) else str(value)


def _record(outcome: Outcome, exact: bool) -> dict[str, Any]:
    """One property in the --json contract: infinite values as the strings "inf" / "-inf"."""
    value = outcome.value
    record: dict[str, Any] = {
        "text": outcome.property.text,
        "value": None if value is None else _json_number(value),
        "satisfied": outcome.satisfied,
    }
    if exact:  # "p/q" when the value is rational (log or a fractional power make it a float)
        if isinstance(value, float):
            record["exact"] = str(value) if math.isinf(value) else None
        else:
            record["exact"] = None if value is None else str(value)
    return record


def _json_number(value: Fraction | float | int) -> float | str:
    """A float; "inf"/"-inf" as strings (JSON has none), and so an exact value beyond float range."""
    if isinstance(value, float):
        return str(value) if math.isinf(value) else value
    try:
        return float(value)
    except OverflowError:
        return _decimal(value)


def run(args: argparse.Namespace) -> int:
    from radrv.check.engine import Checker
    from radrv.check.linear import Exact, Floating
    from radrv.errors import RadrvError
    from radrv.prism import build_dtmc, load_model, load_properties, parse_const_assignments
    from radrv.prism.builder import MAX_STATES
    from radrv.prism.select import select_properties

    if args.tolerance is not None and not args.float:
        raise RadrvError("--tolerance applies to --float only (exact arithmetic has no tolerance)")
    if args.tolerance is not None and not 0 < args.tolerance < 1:
        raise RadrvError(f"--tolerance must be between 0 and 1, not {args.tolerance:g}")
    sys.set_int_max_str_digits(0)  # exact answers of large models have numerators of many digits
    progress = StderrProgress()
    model = load_model(args.model)
    properties = select_properties(load_properties(args.properties, model), args.property)
    constants = parse_const_assignments(args.const)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dtmc = build_dtmc(
            model, constants, progress=lambda explored, found: progress("building", explored, found),
            max_states=args.max_states or MAX_STATES)
    for warning in caught:  # the builder's warnings (deadlocks) as one line each, not Python's format
        print(f"radrv check: warning: {warning.message}", file=sys.stderr)
    arithmetic = Floating(args.tolerance or DEFAULT_TOLERANCE) if args.float else Exact()
    checker = Checker(dtmc, arithmetic, progress)
    for prop in properties:
        checker.validate(prop)
    if not args.json:
        progress.clear()
        print(f"{args.model}: {dtmc.num_states} states, {dtmc.num_transitions} transitions")
        print(_arithmetic_note(arithmetic))
    outcomes = []
    for prop in properties:
        outcomes.append(checker.check(prop))
        if not args.json:
            progress.clear()
            print(_line(outcomes[-1]), flush=True)
    progress.clear()
    if args.json:
        records = [_record(o, not args.float) for o in outcomes]
        print(
            json.dumps(
                {"states": dtmc.num_states, "transitions": dtmc.num_transitions, "properties": records}
            )
        )
    return 0


def _arithmetic_note(arithmetic: Arithmetic) -> str:
    from radrv.check.linear import Floating

    if not isinstance(arithmetic, Floating):
        return "arithmetic: exact rationals"
    return (
        f"arithmetic: floating point (dense LU for blocks up to {arithmetic.dense_limit} states, "
        f"Jacobi iteration to tolerance {arithmetic.tolerance:g} beyond)"
    )


def _line(outcome: Outcome) -> str:
    prop = outcome.property
    text = f'"{prop.name}": {prop.text}' if prop.name else prop.text
    if outcome.satisfied is None:
        return f"{text} = {_show(outcome.value)}"
    verdict = "true" if outcome.satisfied else "false"
    return f"{text} : {verdict}" + ("" if outcome.value is None else f" (value {_show(outcome.value)})")
