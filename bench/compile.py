"""Compile time, radrv against Storm, process against process, as a user runs them.

radrv: ``radrv compile MODEL PROPS --param ... --const ... --json`` as a subprocess.
Storm: a fresh ``python -c`` that imports stormpy, parses the model, fixes the constants, builds
the parametric model (``build_model[RationalFunction]``) and model-checks every property, printing
each rational function. Both start cold and do the whole job, start-up included.

Sizes: the paper's model at MAX_TIME_TRAJECTORY/MAX_TIME = 2/2, 3/4, 4/6, 5/10 (P=?[F s=2],
P=?[F s=7], P=?[F s=8]; other constants as the paper's first configuration), then the public
scaling families (zeroconf n, brp N/MAX, crowds, nand, Herman's and Israeli-Jalfon's rings).
Prints one row per size with the ratio radrv/Storm and ends with one summary line. ``--quick``
skips the large sizes. ij7, whose closed form is too large to expand, is compiled in program form
(``--form program``), said beside its row.

Both run as installed packages run: with their modules' bytecode cached. An editable install under
``PYTHONDONTWRITEBYTECODE`` (this development machine) would compile radrv's sources in every
process (about 50 ms); so both processes get a private bytecode cache (``PYTHONPYCACHEPREFIX``),
filled by a first, untimed run of each.

    python bench/compile.py [--quick] [--runs 5] [--storm-timeout 300] [--cases ij7]
    python bench/compile.py --orders [--quick]   # in-process: elimination orders x coefficient kinds
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "shared" / "radrv" / "data" / "models" / "rad_snag.pm"
BENCH = ROOT / "tests" / "data"  # the public benchmarks, copied unchanged
PAPER_CONST = "P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20"
PAPER_PROPS = ["P=? [F s=2]", "P=? [F s=7]", "P=? [F s=8]"]

STORM = """
import sys, stormpy
path, consts, props = sys.argv[1], sys.argv[2], sys.argv[3]
prog = stormpy.parse_prism_program(path)
if consts:
    prog, _ = stormpy.instantiate_constants(prog, consts)
properties = stormpy.parse_properties(props, prog)
model = stormpy.build_model[stormpy.RationalFunction](prog, properties)
for p in properties:
    print(stormpy.model_checking(model, p).get_value(model.initial_states[0]))
"""


@dataclass(frozen=True)
class Case:
    name: str
    model: Path
    params: str
    consts: str
    props: list[str]
    large: bool = False
    form: str = "closed"  # radrv compile --form: "program" where the closed form is too large to expand


def cases() -> list[Case]:
    out = [
        Case(
            f"paper {a}/{b}",
            PAPER,
            "P2,P4,P5,P7,P8",
            f"{PAPER_CONST},MAX_TIME_TRAJECTORY={a},MAX_TIME={b}",
            PAPER_PROPS,
            large=(a, b) == (5, 10),
        )
        for a, b in ((2, 2), (3, 4), (4, 6), (5, 10))
    ]
    zeroconf = ["P=? [F s=-2]", "P=? [F s=n+1]", "R=? [F (s=-2 | s=n+1)]"]
    out += [
        Case(f"zeroconf n={n}", BENCH / "zeroconf.pm", "pK,pL", f"n={n}", zeroconf, large=n > 256)
        for n in (16, 64, 256, 1024)
    ]
    brp = ["P=? [F s=5]", "P=? [F srep=3]"]
    out += [
        Case(
            f"brp N={n},MAX={m}",
            BENCH / "brp.pm",
            "pK,pL",
            f"N={n},MAX={m},TOMsg=0.5,TOAck=0.5",
            brp,
            large=n * m > 64,
        )
        for n, m in ((16, 2), (32, 2), (64, 2), (16, 4))
    ]
    crowds = ['P=? [F "observe0Greater1"]', 'P=? [F "observeIGreater1"]']
    out += [
        Case(
            f"crowds {c}/{r}",
            BENCH / "crowds.pm",
            "PF,badC",
            f"CrowdSize={c},TotalRuns={r}",
            crowds,
            large=c * r > 15,
        )
        for c, r in ((3, 3), (3, 5), (5, 5))
    ]
    nand = ['P=? [F "target"]', 'R=? [F "end"]']
    out += [
        Case(f"nand N={n},K={k}", BENCH / "nand.pm", "perr,prob1", f"N={n},K={k}", nand, large=n > 5)
        for n, k in ((5, 1), (5, 2), (10, 1))
    ]
    herman = ['R{"steps"}=? [F "stable"]']
    out += [Case(f"hermanP{n} R", BENCH / f"hermanP{n}.pm", "p", "", herman, large=n > 7) for n in (7, 9)]
    out += [
        Case("ij5 P", BENCH / "ij5.pm", "x1,x2,x3,x4,x5", "", ['P=? [F "stable"]']),
        # its closed form is a dense irreducible numerator of degree 30 in each of 7 parameters
        # (~1e10 terms): compiled as the straight-line program of its elimination
        Case("ij7 P (program)", BENCH / "ij7.pm", "x1,x2,x3,x4,x5,x6,x7", "", ['P=? [F "stable"]'],
             large=True, form="program"),
    ]
    return out


REPEAT_UNDER_S = 10.0  # a timing under this is taken ``--runs`` times (the median counts)
_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
_WARM: set[str] = set()  # the programs already run once (their bytecode cached)


def timed(command: list[str], timeout: float) -> float | None:
    """Wall-clock seconds of a whole process, None on timeout; failures abort the benchmark. The
    first time a program runs, it runs once untimed first, to cache its bytecode."""
    program = command[2]
    if program not in _WARM:
        _WARM.add(program)
        timed(command, timeout)
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False,
                              env=_ENV)
    except subprocess.TimeoutExpired:
        return None
    if done.returncode != 0:
        sys.exit(f"failed: {' '.join(command[:4])} ...\n{done.stderr}")
    return time.perf_counter() - start


# the ``radrv`` command installed beside this interpreter, as a user runs it (``-m radrv.cli`` would
# add runpy's imports, about 5 ms, that the installed command does not pay)
_SCRIPT = Path(sys.executable).with_name("radrv")
RADRV = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "radrv.cli"]


def radrv_time(case: Case, props_file: Path) -> float | None:
    command = [
        *RADRV,
        "compile",
        str(case.model),
        str(props_file),
        "--param",
        case.params,
        "--const",
        case.consts,
        "--json",
    ]
    return timed([*command, "--form", case.form], timeout=3600)


def storm_time(case: Case, timeout: float) -> float | None:
    # Storm rejects constants its model does not have, so brp's unused TOMsg/TOAck are dropped
    consts = ",".join(c for c in case.consts.split(",") if not c.startswith(("TOMsg", "TOAck")))
    return timed([sys.executable, "-c", STORM, str(case.model), consts, ";".join(case.props)], timeout)


def orders(quick: bool) -> None:
    """Engine time only (model built once), per elimination order and coefficient kind."""
    from radrv.param.eliminate import ORDERS
    from radrv.param.engine import Engine
    from radrv.param.ratfunc import Ring
    from radrv.prism import build_dtmc, load_model, parse_const_assignments, parse_properties

    kinds = ("fmpz", "fmpq")
    print(f"{'size':<22}" + "".join(f"{o + '/' + k:>18}" for o in ORDERS for k in kinds))
    for case in cases():
        if (quick and case.large) or case.form != "closed" or not case.model.exists():
            continue
        model = load_model(str(case.model))
        props = parse_properties("".join(p + ";\n" for p in case.props), None, model)
        cells = []
        for order in ORDERS:
            for kind in kinds:
                ring = Ring(case.params.split(","), kind)
                dtmc = build_dtmc(model, parse_const_assignments(case.consts), parameters=ring.gens())
                start = time.perf_counter()
                engine = Engine(dtmc, ring, order)
                for prop in props:
                    engine.result(prop)
                cells.append(f"{time.perf_counter() - start:>18.3f}")
        print(f"{case.name:<22}" + "".join(cells), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="skip the large sizes")
    parser.add_argument("--runs", type=int, default=5,
                        help="timings per size and tool, the median counts (sizes under 10 s; default 5)")
    parser.add_argument("--storm-timeout", type=float, default=300.0, help="seconds (default: %(default)s)")
    parser.add_argument("--orders", action="store_true", help="compare elimination orders and coefficients")
    parser.add_argument("--cases", metavar="TEXT", default="", help="only the sizes whose name contains TEXT")
    args = parser.parse_args()
    if args.orders:
        orders(args.quick)
        return
    rows: dict[str, tuple[float | None, float | None]] = {}
    print(f"{'size':<22}{'radrv s':>10}{'Storm s':>10}{'radrv/Storm':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        _ENV["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        for i, case in enumerate(cases()):
            if (args.quick and case.large) or args.cases not in case.name:
                continue
            if not case.model.exists():
                print(f"{case.name:<22}  (model not available)")
                continue
            props_file = Path(tmp) / f"{i}.pctl"
            props_file.write_text("".join(p + ";\n" for p in case.props))
            mine = median_of(args.runs, functools.partial(radrv_time, case, props_file))
            storm = median_of(args.runs, functools.partial(storm_time, case, args.storm_timeout))
            rows[case.name] = (mine, storm)
            note = "  (radrv: --form program)" if case.form != "closed" else ""
            print(
                f"{case.name:<22}{_s(mine)}{_s(storm)}{_ratio(mine, storm, args.storm_timeout):>13}{note}",
                flush=True,
            )
    print(summary(rows, args.storm_timeout))


def median_of(runs: int, run: Callable[[], float | None]) -> float | None:
    """The median of ``runs`` timings; a run over ``REPEAT_UNDER_S`` (or timed out) is not repeated:
    there one sample is enough, and a time-out would cost minutes each."""
    first = run()
    if runs <= 1 or first is None or first > REPEAT_UNDER_S:
        return first
    times = [first, *(run() for _ in range(runs - 1))]
    return None if None in times else statistics.median(t for t in times if t is not None)


def _s(t: float | None) -> str:
    return f"{'timeout':>10}" if t is None else f"{t:>10.2f}"


def _ratio(mine: float | None, storm: float | None, timeout: float) -> str:
    if mine is None:
        return "-"
    return f"< {mine / timeout:.3f}" if storm is None else f"{mine / storm:.3f}"


def summary(rows: dict[str, tuple[float | None, float | None]], timeout: float) -> str:
    ratios = {k: m / s for k, (m, s) in rows.items() if m is not None and s is not None}
    worst = max(ratios, key=ratios.get) if ratios else "-"
    parts = [f"worst radrv/Storm {ratios[worst]:.2f} ({worst})" if ratios else "Storm finished no size"]
    paper = {k: r for k, r in ratios.items() if k.startswith("paper")}
    if paper:
        key = max(paper, key=paper.get)
        parts.append(f"paper model worst {paper[key]:.3f} ({key})")
    return "compile: " + "; ".join(parts) + " (goal: <= 0.5 at every size of the paper model)"


if __name__ == "__main__":
    main()
