"""``radrv compile MODEL PROPS --param ... --const ...``: closed-form rational functions of
properties of a parametric DTMC, printed and optionally saved as an artifact."""

from __future__ import annotations

import argparse
import sys
from typing import Any

DESCRIPTION = """\
Compute each property's exact value as a rational function of the parameters (undefined
constants named by --param), by graph reduction and state elimination (P=? [F/U/G]), elimination
with rewards (R=? [F φ]; inf when the target is missed with positive probability) and exact
unrolling (F<=k, U<=k, G<=k, C<=k). Bounds (P<=0.1 [...], ... <= MAX) are kept for the verifier.
Where a closed form is too large to expand (Israeli-Jalfon's ring of 7), --form program keeps
each eliminated property as the straight-line program of its elimination: the same function,
exact at rational points, evaluated like any other.
"""

EPILOG = """\
examples:
  T=MAX_TIME_TRAJECTORY=2,MAX_TIME=2
  radrv compile models/rad_snag.pm models/rad_snag.pctl --param P2,P4,P5,P7,P8 \\
      --const "P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,$T"
  radrv compile model.pm model.pctl -param 'P2=0.06:0.07,P3=0.05:0.1' -const '...' -o rad.artifact.json

PRISM's own spelling (-param with ranges, -const) is accepted; ranges become the artifact's region,
on which the model is checked to be well defined (rows sum to 1, branches within [0, 1]).
exit status: 0 on success; 2 on a usage, parse or semantic error.
"""


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    from radrv.cli.prism_args import add_inputs, add_outputs
    from radrv.param.eliminate import DEFAULT_ORDER, ORDERS
    from radrv.param.program import FORMS

    add_inputs(parser, DESCRIPTION, EPILOG, "values of the other undefined constants")
    parser.add_argument(
        "--param",
        "-param",
        default="",
        metavar="'P2,P4=0.8:0.9'",
        help="parameters (undefined constants left open), optionally with ranges low:high",
    )
    parser.add_argument("-o", "--output", metavar="ARTIFACT", help="write the artifact (JSON) to this file")
    parser.add_argument(
        "--order",
        choices=ORDERS,
        default=DEFAULT_ORDER,
        help="state elimination order (default: %(default)s; see docs/parametric.md)",
    )
    parser.add_argument(
        "--form",
        choices=FORMS,
        default=FORMS[0],
        help="closed: expanded rational functions (default); program: the elimination as a "
        "straight-line program, for closed forms too large to expand",
    )
    add_outputs(parser, "compile")


def run(args: argparse.Namespace) -> int:
    from radrv.param.compile import compile_properties
    from radrv.prism import parse_const_assignments, parse_param_ranges

    sys.set_int_max_str_digits(0)
    artifact = compile_properties(
        args.model,
        args.properties,
        parse_param_ranges(args.param),
        parse_const_assignments(args.const),
        select=args.property,
        order=args.order,
        max_states=args.max_states,
        form=args.form,
    )
    for warning in artifact.data.warnings:
        print(f"radrv compile: warning: {warning}", file=sys.stderr)
    if args.output:
        artifact.save(args.output)
    if args.json:
        import msgspec

        print(msgspec.json.encode(summary(artifact)).decode())
        return 0
    print(f"parameters: {', '.join(artifact.parameters) or '(none)'}")
    for p in artifact.properties:
        label = f'"{p.name}": {p.text}' if p.name else p.text
        bound = f", bound {p.bound[0]} {p.bound[1]:g}" if p.bound else ""
        print(f"{label}  ({p.kind}{bound})\n  = {p.expression}")
    if args.output:
        print(f"artifact written to {args.output}")
    return 0


def summary(artifact: Any) -> dict[str, Any]:
    """The --json document: parameters and, per property, text, kind, bound and expression."""
    return {
        "parameters": artifact.parameters,
        "properties": [
            {
                "name": p.name,
                "text": p.text,
                "kind": p.kind,
                "bound": {"op": p.bound[0], "value": p.bound[1]} if p.bound else None,
                "expression": p.expression,
            }
            for p in artifact.properties
        ],
    }
