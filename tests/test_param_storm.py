"""Differential tests: radrv's closed forms equal Storm's parametric results symbolically.

Both engines read the same PRISM files; Storm's rational functions are converted term by term
into radrv's canonical form, so equality is exact (after cancellation on both sides)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from radrv.param.compile import compile_model
from radrv.param.ratfunc import Ring
from radrv.param.stormbridge import storm_function
from radrv.prism import build_dtmc, load_model, parse_const_assignments, parse_properties

stormpy = pytest.importorskip("stormpy", reason="differential tests need stormpy")

BENCH = Path(__file__).resolve().parent / "data"  # the public benchmarks, copied unchanged
PAPER = Path(__file__).resolve().parent.parent / "shared" / "radrv" / "data" / "models" / "rad_snag.pm"
RUNTIME = PAPER.with_name("rad_snag_runtime.pm")
PAPER_CONST = (
    "P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,MAX_TIME_TRAJECTORY=2,MAX_TIME=2"
)

# (model, constants, parameters, properties): reachability, until, globally and rewards
CASES = [
    (PAPER, PAPER_CONST, ["P2", "P4", "P5", "P7", "P8"],
     ['P=? [F s=7]', 'P=? [F s=2]', 'P=? [F s=8]', 'R{"reward_s7"}=? [F s=3]', 'R{"cost_s2"}=? [F s=9]',
      'R{"time"}=? [F s=3]']),
    (PAPER, "P4=0.88,P5=0.7,P6=0.05,P7=0.8,P8=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,"
     "MAX_TIME_TRAJECTORY=3,MAX_TIME=4", ["P2", "P3"],
     ['P=? [F s=2]', 'P=? [F s=7]', 'R{"cost_s2"}=? [F s=3]']),
    # the runtime's instance, with a trajectory longer than the retry budget (the appendix refuses it)
    (RUNTIME, "P3=0.3,P4=0.5,P5=0.2,P6=0.7,P8=0.2,P9=0.9,p10=0.3,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,"
     "MAX_TIME_TRAJECTORY=4,MAX_TIME=3", ["P2", "P7"],
     ['P=? [F s=8]', 'P=? [F s=7]', 'R{"cost_s8"}=? [F s=3]']),
    (BENCH / "die2.pm", "", ["p", "q"], ['P=? [F "one"]', 'P=? [F s=7&d=2]', 'R=? [F "done"]']),
    (BENCH / "mult_param.pm", "", ["p", "q", "r"], ['P=? [F d>2]', 'R=? [F s=7]']),
    (BENCH / "pctl.pm", "", ["p"],
     ['P=? [ F s=2 ]', 'P=? [ G s<2 ]', 'P=? [ s!=1 U s=3 ]', 'R{"time"}=? [ F s>1 ]']),
    (BENCH / "complex1.pm", "z=0.5", ["p"], ['P=?[ F s=10 ]', 'R=?[ F s=10 ]']),
    (BENCH / "zeroconf.pm", "n=16", ["pK", "pL"],
     ['P=? [F s=-2]', 'P=? [F s=n+1]', 'R=? [F (s=-2 | s=n+1)]']),
    (BENCH / "crowds.pm", "CrowdSize=3,TotalRuns=3", ["PF", "badC"],
     ['P=? [F "observe0Greater1"]', 'P=? [F "observeIGreater1"]']),
    (BENCH / "brp_rewards.pm", "N=16,MAX=2,pL=0.9,TOAck=0.5", ["TOMsg", "pK"],
     ['R=? [F ((s=5) | (s=0&srep=3))]']),
    (BENCH / "nand.pm", "N=5,K=1", ["perr", "prob1"], ['P=? [F "target"]', 'R=? [F "end"]']),
    (BENCH / "hermanP3.pm", "", ["p"], ['P=? [F "stable"]', 'R{"steps"}=? [F "stable"]']),
    (BENCH / "ij3.pm", "", ["x1", "x2", "x3"], ['P=? [F "stable"]', 'R{"steps"}=? [F "stable"]']),
]


def storm_results(path: Path, constants: str, props: list[str], ring: Ring) -> list[object]:
    prog = stormpy.parse_prism_program(str(path))
    if constants:
        prog, _ = stormpy.instantiate_constants(prog, constants)
    parsed = stormpy.parse_properties(";".join(props), prog)
    model = stormpy.build_model[stormpy.RationalFunction](prog, parsed)
    out: list[object] = []
    for p in parsed:
        value = stormpy.model_checking(model, p).get_value(model.initial_states[0])
        out.append("inf" if str(value) == "inf" else storm_function(value, ring))
    return out


@pytest.mark.parametrize(
    ("path", "constants", "params", "props"), CASES, ids=lambda c: getattr(c, "name", None)
)
def test_closed_forms_equal_storms(path: Path, constants: str, params: list[str], props: list[str]) -> None:
    model = load_model(str(path))
    parsed = parse_properties("\n".join(p + ";" for p in props), None, model)
    artifact, results = compile_model(
        model, parsed, dict.fromkeys(params), parse_const_assignments(constants), build=build_dtmc
    )
    ring = Ring(params)
    theirs = storm_results(path, constants, props, ring)
    for text, mine, expected in zip(props, results, theirs, strict=True):
        got = "inf" if artifact.properties[props.index(text)].infinite else ring.coerce(mine.value)
        assert got == expected, text


def test_index_lists_the_benchmarks_used() -> None:
    """The cases above come from the benchmark index (guards against renamed files)."""
    listed = {e["model"] for e in json.loads((BENCH / "benchmarks-index.json").read_text())}
    used = {c[0].name for c in CASES if c[0].parent == BENCH}
    assert used <= listed
    assert len(used) >= 5
