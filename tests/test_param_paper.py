"""The paper's own closed forms, typed in from its TeX (Sec. 5.2 and Appendix B), are exactly what
radrv computes with the paper's two PRISM+PARAM configurations (Appendix A)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from radrv.errors import RadrvError
from radrv.param.compile import compile_properties
from radrv.param.ratfunc import Ring
from radrv.param.settings import shipped_settings
from radrv.prism import parse_const_assignments, parse_param_ranges

MODELS = Path(__file__).resolve().parent.parent / "shared" / "radrv" / "data" / "models"
MODEL = MODELS / "rad_snag.pm"
# Appendix A, configuration 1 (mitigation success) and 2 (undetected escalation), verbatim
PARAM_1 = "P2=0.06:0.07,P4=0.087:0.88,P5=0.6:0.7,P7=0.07:0.8,P8=0.04:0.05"
CONST_1 = ("P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,"
           "BASE_REWARD_S3=20,MAX_COST=100,MAX_TIME_TRAJECTORY=2,MAX_TIME=2")
PARAM_2 = "P2=0.06:0.07,P3=0.05:0.1"
CONST_2 = ("P4=0.88,P5=0.7,P6=0.05,P7=0.8,P8=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,"
           "MAX_COST=100,MAX_TIME_TRAJECTORY=2,MAX_TIME=2")


def compile_text(tmp_path: Path, text: str, param: str, const: str):
    props = tmp_path / "p.pctl"
    props.write_text(text)
    return compile_properties(MODEL, props, parse_param_ranges(param), parse_const_assignments(const))


def appendix_b(ring: Ring):
    """Appendix B's numerator and denominator, term by term as printed."""
    p2, p4, p5, p7, p8 = (ring.gen(n) for n in ("P2", "P4", "P5", "P7", "P8"))
    num = (10000 * p8**2 * p5**2 * p4**2 * p2**2 - 20000 * p8 * p5**2 * p4**2 * p2**2
           + 2000 * p8**2 * p5**2 * p4 * p2**2 + 100 * p8 * p7**2 * p5 * p4 * p2**2
           + 10000 * p5**2 * p4**2 * p2**2 - 500 * p8 * p5 * p4**2 * p2**2 - 2000 * p8 * p5**2 * p4 * p2**2
           - 200 * p8 * p7 * p5 * p4 * p2**2
           + 100 * p8**2 * p5**2 * p4 * p2 + 5 * p8 * p7**2 * p5 * p4 * p2 + 500 * p5 * p4**2 * p2**2
           - 2000 * p8 * p5 * p4 * p2**2
           - 100 * p7**2 * p4 * p2**2 - 100 * p8 * p5**2 * p4 * p2 - 10 * p8 * p7 * p5 * p4 * p2
           + 2000 * p5 * p4 * p2**2
           + 200 * p7 * p4 * p2**2 - 100 * p8 * p5 * p4 * p2 - 5 * p7**2 * p4 * p2 + 100 * p5 * p4 * p2
           + 10 * p7 * p4 * p2)
    den = (10000 * p8**2 * p5**2 * p4**2 * p2**2 - 20000 * p8 * p5**2 * p4**2 * p2**2
           + 4000 * p8**2 * p5**2 * p4 * p2**2 + 10000 * p5**2 * p4**2 * p2**2
           - 500 * p8 * p5 * p4**2 * p2**2 - 4000 * p8 * p5**2 * p4 * p2**2 + 400 * p8**2 * p5**2 * p2**2
           + 200 * p8**2 * p5**2 * p4 * p2
           + 500 * p5 * p4**2 * p2**2 - 4100 * p8 * p5 * p4 * p2**2 - 200 * p8 * p5**2 * p4 * p2
           + 40 * p8**2 * p5**2 * p2
           + 4000 * p5 * p4 * p2**2 - 800 * p8 * p5 * p2**2 - 205 * p8 * p5 * p4 * p2 + p8**2 * p5**2
           + 100 * p4 * p2**2
           + 200 * p5 * p4 * p2 - 80 * p8 * p5 * p2 + 400 * p2**2 + 5 * p4 * p2 - 2 * p8 * p5 + 40 * p2 + 1)
    return num, den


def test_mitigation_success_is_appendix_b(tmp_path: Path) -> None:
    artifact = compile_text(tmp_path, "P=? [F s=7];", PARAM_1, CONST_1)
    assert artifact.parameters == ["P2", "P4", "P5", "P7", "P8"]
    mine = artifact.function("P=? [F s=7]")
    num, den = appendix_b(Ring(artifact.parameters))
    # symbolic equality both ways: canonical forms, and cross-multiplied polynomials
    assert mine == num / den
    assert mine.num * den.num == mine.den * num.num


def test_undetected_escalation_is_equation_2(tmp_path: Path) -> None:
    artifact = compile_text(tmp_path, "P=? [F s=2];", PARAM_2, CONST_2)
    ring = Ring(artifact.parameters)
    p2, p3 = ring.gen("P2"), ring.gen("P3")
    assert artifact.function("P=? [F s=2]") == (100 * p3 * p2 + 98 * p2 - 99) / (88 * p2 - 100)


def test_region_and_unused_constant(tmp_path: Path) -> None:
    """-param ranges become the region; MAX_COST (not in the model) is accepted with a warning."""
    artifact = compile_text(tmp_path, "P=? [F s=2];", PARAM_2, CONST_2)
    assert artifact.region == {"P2": (0.06, 0.07), "P3": (0.05, 0.1)}
    assert any("MAX_COST" in w for w in artifact.data.warnings)


def test_ill_defined_region_is_reported(tmp_path: Path) -> None:
    """With P9=0.1, 1-(P2+P9) < 0 once P2 > 0.9: the paper's heatmap range p2 in [0,1] crosses it."""
    artifact = compile_text(tmp_path, "P=? [F s=2];", "P2=0:1,P3=0.05:0.1", CONST_2)
    bad = [w for w in artifact.data.warnings if "outside [0, 1]" in w]
    assert len(bad) == 1
    assert "P2=1," in bad[0]  # the failing grid point (a corner of the region)


GUARDED = """dtmc
const double p;
module m
  x : [0..2] init 0;
  [] x=0 & p>1/2 -> p:(x'=1) + (1-p):(x'=2);
  [] x>0 -> true;
endmodule
"""


def test_parameter_in_a_guard_is_refused(tmp_path: Path) -> None:
    """Parameters may only appear in probabilities and rewards; the error names the place."""
    (tmp_path / "g.pm").write_text(GUARDED)
    (tmp_path / "g.pctl").write_text("P=? [F x=1];")
    with pytest.raises(RadrvError) as err:
        compile_properties(tmp_path / "g.pm", tmp_path / "g.pctl", ["p"])
    assert "g.pm:5:" in str(err.value)


def test_shipped_requirements_and_what_is_trivial() -> None:
    """H2 holds with probability 1 (aborts restart the task) and H5 as written is identically 0."""
    s = shipped_settings()
    artifact = compile_properties(s.model, s.properties, s.region, s.constants)
    assert artifact.data.warnings == []  # well defined on the shipped region
    names = {p.name for p in artifact.properties}
    assert {"H1", "H2", "H3", "H3_cost", "H4", "H4_reward", "H5"} <= names
    assert artifact.function("H2") == 1
    assert artifact.function("H5") == 0
    kinds = {p.name: p.kind for p in artifact.properties}
    assert kinds["H3_cost"] == "reward" and kinds["H5"] == "bounded" and kinds["H3"] == "reachability"
    bounds = {p.name: p.bound for p in artifact.properties}
    assert bounds["H1"] == ("<=", 0.1) and bounds["H3"] == ("<=", 0.3) and bounds["H5"] == (">=", 0.95)
    assert bounds["H4"] is None and bounds["H4_reward"] is None  # an objective, not a threshold
    # the true expected cost over the session is at least the proxy C_S2 * P[F s=2]
    point = {n: (lo + hi) / 2 for n, (lo, hi) in artifact.region.items()}
    values = artifact.evaluate(point)
    assert values["H3_cost"] >= values["H3"] > 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("S=? [ s=3 ];", "does not support S (steady-state)"),
        ('R{"time"}=? [ I=3 ];', "does not support I=k"),
        ("P>0.5 [ F s=3 ] & P<0.2 [ F s=2 ];", "only + - * / may combine queries"),
        ('R{"nope"}=? [ F s=3 ];', 'reward structure "nope"'),
        ("s=3 & !trajectory_complete;", "a property must contain a P or R query"),
        ("max(P=? [ F s=3 ], 0.5);", "only + - * / may combine queries"),
        ("P=? [ F P>0.5 [ F s=7 ] ];", "does not support a P or R query inside a path formula"),
    ],
)
def test_unsupported_properties_are_refused_with_the_place(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(RadrvError, match=re.escape(message)) as err:
        compile_text(tmp_path, text, PARAM_2, CONST_2)
    assert ":1:" in str(err.value)


def test_the_shipped_region_holds_the_estimators_priors() -> None:
    """The box the shipped settings check for well-definedness contains the point the runtime starts
    from (the estimator's priors), and every branch sum stays positive on it."""
    from radrv.runtime.config import load_config

    region = shipped_settings().region
    priors = load_config().estimator.priors
    assert set(priors) == set(region)
    outside = {p: v for p, v in priors.items() if not region[p][0] <= v <= region[p][1]}
    assert outside == {}
    for a, b in (("P2", "P9"), ("P3", "P4"), ("P5", "P6")):
        assert region[a][1] + region[b][1] < 1, (a, b)
