"""``radrv heatmap ARTIFACT``: one property of a compiled artifact over two parameters, as a picture."""

from __future__ import annotations

import argparse
import math
import re
import sys
from typing import TYPE_CHECKING, Any

from radrv.cli.formatters import RawDescriptionHelpFormatter

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from radrv.param.artifact import Artifact, PropertyInfo

_ROW_TOLERANCE = 1e-12  # 1 - (0.9 + 0.1) is -2.8e-17 in floating point: still a distribution

DESCRIPTION = """\
Draw one property of a compiled artifact as an annotated heatmap over two of its parameters
(the paper's Figures 3-6): a colour bar, dashed contour lines labelled with their level (and name),
hatched zones labelled inside themselves, and grey where a point lies outside the artifact's
declared region, where a row of the chain is not a distribution (with --model) or where the value
is undefined. The other parameters are fixed with --fix; any left unfixed take the midpoint of
their declared region (with a warning).
"""

EPILOG = """\
examples (the paper's figures; see docs/figures.md):
  radrv heatmap s7.json --x P7 --y P8 --fix 'P2=0.9,P4=0.7,P5=0.65' \\
      --contours '0.5=Safety Threshold' --zones 'Safe Zone:>0.6' -o fig3.png
  radrv heatmap s2.json --x P2 --y P3 --scale 10 --zones 'Alert Zone:>=0.3,Safe Zone:<0.3' -o fig5.pdf

exit status: 0 when the picture was written; 2 on a usage error or a broken artifact.
"""


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.description = DESCRIPTION
    parser.epilog = EPILOG
    parser.formatter_class = RawDescriptionHelpFormatter
    parser.add_argument("artifact", help="artifact written by radrv compile -o")
    parser.add_argument("--x", required=True, metavar="PARAM", help="parameter along the horizontal axis")
    parser.add_argument("--y", required=True, metavar="PARAM", help="parameter along the vertical axis")
    parser.add_argument("--fix", default="", metavar="'P2=0.9,P4=0.7'", help="values of the other parameters")
    parser.add_argument(
        "--property",
        metavar="NAME_OR_INDEX",
        help="the property to draw: its name or 1-based position in the artifact (default: the first)",
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="multiply the property by this (e.g. C_S2 for a cost view)"
    )
    parser.add_argument("--contours", default="", metavar="'0.5=Safety Threshold,0.8'", help="contour levels")
    parser.add_argument(
        "--zones", default="", metavar="'Safe Zone:>=0.6,High Risk:<0.5'", help="named zones, hatched"
    )
    parser.add_argument(
        "--range-x", metavar="LOW:HIGH", help="x range (default: the declared region of --x, else 0:1)"
    )
    parser.add_argument(
        "--range-y", metavar="LOW:HIGH", help="y range (default: the declared region of --y, else 0:1)"
    )
    parser.add_argument(
        "--model",
        metavar="MODEL",
        help="the PRISM model the artifact was compiled from: also grey out points where a row of the "
        "chain is not a distribution (a branch probability outside [0, 1])",
    )
    parser.add_argument("--resolution", type=int, default=400, help="grid points per axis (default: 400)")
    parser.add_argument("--title", help="title (default: the property and the fixed parameters)")
    parser.add_argument("--label", help="colour-bar label (default: the property, scaled if --scale)")
    parser.add_argument("-o", "--output", required=True, metavar="FIG", help="picture: .png, .svg or .pdf")


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.param import heatmap as hm
    from radrv.param.artifact import load_artifact

    hm.output_format(args.output)
    contours = hm.parse_contours(args.contours)
    zones = hm.parse_zones(args.zones)
    fixed = hm.parse_point(args.fix, "--fix")
    if not 2 <= args.resolution <= 4000:
        raise RadrvError(f"--resolution: {args.resolution} is not between 2 and 4000")
    if args.x == args.y:
        raise RadrvError(f"--x and --y are both {args.x!r}: give two different parameters")
    artifact = load_artifact(args.artifact)
    fixed = _others(artifact, args, fixed)
    prop = _select(artifact, args.property)
    if prop.infinite:
        raise RadrvError(f"property {prop.key!r} is infinite everywhere: there is nothing to draw")
    x = hm.Axis(args.x, *_range(artifact, args.x, args.range_x, "--range-x"))
    y = hm.Axis(args.y, *_range(artifact, args.y, args.range_y, "--range-y"))
    title = args.title or _title(prop, fixed, args.scale)
    labels = hm.Labels(title, args.label or _value_label(prop, args.scale))

    def values(points: Any) -> Any:
        return artifact.evaluate_many(points)[prop.key]

    rows_ok = _rows_are_distributions(args.model, artifact) if args.model else None
    unchecked = [n for n in (x.name, y.name) if n not in artifact.region]
    if unchecked and rows_ok is None:
        _warn(f"{', '.join(unchecked)} has no declared region: rows of the chain are not checked there "
              "(--model greys out where a row is not a distribution)")
    drawn = hm.plot_heatmap(
        values, x, y, fixed, args.output, labels=labels, contours=contours, zones=zones,
        resolution=args.resolution, scale=args.scale, region=artifact.region, well_defined=rows_ok,
    )
    for note in [*artifact.data.warnings, *drawn.notes]:
        _warn(note)
    size = f"{args.resolution}x{args.resolution} points"
    print(f"{args.output}: {prop.key} over {x.name} x {y.name}, {size}, values {_span(drawn.grid.values)}")
    return 0


def _others(artifact: Artifact, args: argparse.Namespace, fixed: dict[str, float]) -> dict[str, float]:
    """Check the named parameters exist and give every parameter off the axes a value."""
    from radrv.errors import RadrvError

    known = ", ".join(artifact.parameters)
    for option, name in (("--x", args.x), ("--y", args.y), *(("--fix", n) for n in fixed)):
        if name not in artifact.parameters:
            raise RadrvError(f"{option}: {name!r} is not a parameter of {args.artifact} (it has {known})")
        if option == "--fix" and name in (args.x, args.y):
            raise RadrvError(f"--fix: {name!r} is drawn along an axis and cannot also be fixed")
    for name, value in fixed.items():
        low, high = artifact.region.get(name, (-math.inf, math.inf))
        if not low <= value <= high:
            _warn(f"--fix: {name}={value:g} is outside its declared region [{low:g}, {high:g}]: all masked")
    point = dict(fixed)
    for name in artifact.parameters:
        if name in (args.x, args.y) or name in point:
            continue
        if name not in artifact.region:
            raise RadrvError(f"--fix: give a value for {name!r} (it has no declared region to take a middle)")
        low, high = artifact.region[name]
        point[name] = (low + high) / 2
        _warn(f"{name} is not fixed: using {point[name]:g}, the middle of its region [{low:g}, {high:g}]")
    return point


def _rows_are_distributions(model_path: str, artifact: Artifact) -> Callable[[Mapping[str, Any]], Any]:
    """Rebuild the artifact's chain from its model; the test that every parametric branch is in [0, 1].

    The model's hash (text and constants) must be the artifact's, so the rows are the ones compiled.
    """
    from fractions import Fraction

    import numpy as np

    from radrv.errors import RadrvError
    from radrv.param.compile import model_hash
    from radrv.param.evaluator import straight_line
    from radrv.param.ratfunc import Ring
    from radrv.prism.builder import build_dtmc
    from radrv.prism.parser import load_model

    model = load_model(model_path)
    given = {name: Fraction(text) for name, text in artifact.data.constants.items()}
    constants = {name: int(v) if v.denominator == 1 else v for name, v in given.items()}
    if model_hash(model.source, constants) != artifact.data.model_hash:
        raise RadrvError(f"--model: {model_path} is not what the artifact was compiled from (hashes differ)")
    ring = Ring(artifact.parameters)
    dtmc = build_dtmc(model, constants, parameters=ring.gens())
    branches = {ring.coerce(p) for row in dtmc.rows for p in row.values()}
    parts = [(b.numerator_terms(), b.denominator_terms()) for b in branches if not b.is_constant()]
    names = artifact.parameters
    branch_values = straight_line(parts, len(names))  # the same compiled Horner forms as compile's check

    def rows_ok(points: Mapping[str, Any]) -> Any:
        cols = [np.asarray(points[name], dtype=float) for name in names]
        ok = np.ones(np.broadcast_shapes(*(c.shape for c in cols)), dtype=bool)
        with np.errstate(all="ignore"):
            for branch in branch_values(*cols) if parts else ():
                ok &= (branch >= -_ROW_TOLERANCE) & (branch <= 1 + _ROW_TOLERANCE)
        return ok

    return rows_ok


def _select(artifact: Artifact, wanted: str | None) -> PropertyInfo:
    from radrv.errors import RadrvError

    props = artifact.properties
    if not props:
        raise RadrvError("the artifact holds no property")
    if wanted is None:
        return props[0]
    if wanted.isdigit() and 1 <= int(wanted) <= len(props):
        return props[int(wanted) - 1]
    for prop in props:
        if wanted in (prop.name, prop.text):
            return prop
    names = ", ".join(f'"{p.name}"' for p in props if p.name) or "none"
    raise RadrvError(f"--property: no property {wanted!r}: give a name (named: {names}) or 1 to {len(props)}")


def _range(artifact: Artifact, name: str, text: str | None, option: str) -> tuple[float, float]:
    from radrv.param.heatmap import parse_range

    if text is not None:
        return parse_range(text, option)
    return artifact.region.get(name, (0.0, 1.0))


def _title(prop: PropertyInfo, fixed: dict[str, float], scale: float) -> str:
    head = f"{prop.name}: {prop.text}" if prop.name else prop.text
    head = head if scale == 1 else f"{scale:g} · ({head})"
    rest = ", ".join(f"{name}={value:g}" for name, value in fixed.items())
    return f"{head}\n{rest}" if rest else head


_ONE_P_QUERY = re.compile(r"P(min|max)?\s*(=\s*\?|[<>]=?[^\[]*)\s*\[[^\[\]]*\]")


def _value_label(prop: PropertyInfo, scale: float) -> str:
    """What the colour stands for: a probability (one P query), an expected reward (a cost when named
    so), or the value of an expression over queries (``R_S7 * P=? [F s=7]`` is not a probability)."""
    if prop.kind == "reward":
        what = "expected cost" if "cost" in prop.text.lower() else "expected reward"
    elif _ONE_P_QUERY.fullmatch(prop.text.strip()):
        what = "probability"
    else:
        what = "value of"
    return f"{what} {prop.text}" if scale == 1 else f"{scale:g} · {prop.text}"


def _span(values: Any) -> str:
    import numpy as np

    finite = values[np.isfinite(values)]
    if not finite.size:
        return "none (all masked)"
    return f"{finite.min() + 0.0:.4g} to {finite.max() + 0.0:.4g}"  # + 0.0: no "-0"


def _warn(message: str) -> None:
    print(f"radrv heatmap: warning: {message}", file=sys.stderr)
