"""Parser: PRISM's precedence and typing, exact literals, renaming, property forms, --const strings."""

from __future__ import annotations

from fractions import Fraction as F
from pathlib import Path

import pytest
from radrv.errors import RadrvError
from radrv.prism import (
    ast,
    load_model,
    load_properties,
    parse_const_assignments,
    parse_model,
    parse_param_ranges,
    parse_properties,
)

DATA = Path(__file__).parent / "data"


def show(e: ast.Expr) -> str:
    """Fully parenthesised form, to see how the parser grouped an expression."""
    if isinstance(e, ast.Literal):
        return str(e.value).lower() if isinstance(e.value, bool) else str(e.value)
    if isinstance(e, ast.Ident):
        return e.name
    if isinstance(e, ast.LabelRef):
        return f'"{e.name}"'
    if isinstance(e, ast.Unary):
        return f"({e.op}{show(e.operand)})"
    if isinstance(e, ast.Binary):
        return f"({show(e.left)} {e.op} {show(e.right)})"
    if isinstance(e, ast.Ite):
        return f"({show(e.cond)} ? {show(e.then)} : {show(e.other)})"
    if isinstance(e, ast.Call):
        return f"{e.func}({', '.join(show(a) for a in e.args)})"
    return type(e).__name__


def expr(text: str) -> ast.Expr:
    (prop,) = parse_properties(text)
    return prop.expr


@pytest.mark.parametrize(
    ("text", "grouped"),
    [
        ("1 + 2 * 3 - 4 / 5", "((1 + (2 * 3)) - (4 / 5))"),
        ("-a * b", "((-a) * b)"),
        ("a - b - c", "((a - b) - c)"),
        ("a < b = c > d", "((a < b) = (c > d))"),
        ("!a = b", "(!(a = b))"),
        ("!a & b", "((!a) & b)"),
        ("a | b & c", "(a | (b & c))"),
        ("a <=> b | c", "(a <=> (b | c))"),
        ("a => b <=> c", "(a => (b <=> c))"),
        ("a => b => c", "((a => b) => c)"),
        ("a ? b : c ? d : e", "(a ? b : (c ? d : e))"),
        ("a | b ? 1 : 2", "((a | b) ? 1 : 2)"),
        ("min(a, b+1, 3) * pow(2, x) + q^2", "((min(a, (b + 1), 3) * pow(2, x)) + pow(q, 2))"),
        ("s != 1 & floor(x) >= ceil(y) & mod(i, n) <= log(a, 2)",
         "(((s != 1) & (floor(x) >= ceil(y))) & (mod(i, n) <= log(a, 2)))"),
    ],
)
def test_precedence_follows_the_prism_manual(text: str, grouped: str) -> None:
    assert show(expr(text)) == grouped


def test_literals_are_exact_and_typed() -> None:
    assert expr("0.4") == ast.Literal(expr("0.4").pos, F(2, 5))
    assert expr("1e-3").value == F(1, 1000)  # type: ignore[attr-defined]
    assert expr("2.5E2").value == F(250)  # type: ignore[attr-defined]
    three = expr("3").value  # type: ignore[attr-defined]
    assert three == 3 and type(three) is int


def test_model_declarations() -> None:
    m = parse_model("""probabilistic
const N = 3;
const double p;
const bool b = true;
global g : [0..N] init 1;
formula f = g + 1;
module m
  s : [-1..N+1] init -1;
  t : bool;
  [act] s=0 -> p : (s'=1) & (t'=!t) + 1-p : true;
  [] s>0 -> (s'=0);
endmodule
label "done" = s=N;
rewards "r"
  s=0 : 2;
  [act] true : 1.5;
  [] t : 1;
endrewards
rewards true : 1; endrewards
""")
    assert m.type == "dtmc"
    assert [(c.name, c.type, c.value is None) for c in m.constants] == [
        ("N", "int", False), ("p", "double", True), ("b", "bool", False)]
    assert m.globals[0].name == "g" and m.formulas[0].name == "f" and m.labels[0].name == "done"
    cmd = m.modules[0].commands[0]
    assert cmd.action == "act" and len(cmd.updates) == 2
    assert [a.var for a in cmd.updates[0].assignments] == ["s", "t"]
    assert cmd.updates[1].assignments == ()
    sure = m.modules[0].commands[1].updates[0]
    assert sure.prob.value == 1 and sure.assignments[0].var == "s"  # type: ignore[attr-defined]
    items = m.rewards[0].items
    assert [(i.action, show(i.value)) for i in items] == [(None, "2"), ("act", "3/2"), ("", "1")]
    assert m.rewards[1].name is None


def test_renaming_expands_into_a_copy_with_new_names() -> None:
    m = load_model(DATA / "herman5.pm")
    p2 = next(mod for mod in m.modules if mod.name == "process2")
    assert [v.name for v in p2.variables] == ["x2", "x2new", "i2", "c2"]
    guard = p2.commands[1].guard
    assert show(guard) == "(((i2 & (!c2)) & c1) & (x2 = x1))"
    assert p2.commands[0].action == "initial"


def test_every_copied_benchmark_parses() -> None:
    for path in sorted(DATA.glob("*.pm")):
        assert load_model(path).modules, path


def test_property_forms() -> None:
    props = parse_properties("""// comment line
"reach": P=? [ F  s=2 ]   // trailing comment
P<=0.1 [F<=5 "done"]; Pmax>=1/2 [s<3 U<=k s=3]
Pmin=? [G<=4 !s=1]
P=? [X s=1]
R{"r"}=? [F s=2]
R{"r"}max<=3 [C<=k]
Rmin=? [F "done"]
R{2}=? [I=3]
R=? [S]
S=? [s=1]
10 * P=? [F s=2] + P=? [F<3 s=1]
C_S2 * P=? [F s=2] <= 3
""")
    assert [p.name for p in props] == ["reach"] + [None] * 12
    assert props[0].text == "P=? [ F s=2 ]"
    reach = props[0].expr
    assert isinstance(reach, ast.ProbQuery) and reach.bound is None and reach.path.left is None
    bounded = props[1].expr
    assert bounded.bound.op == "<=" and bounded.bound.value.value == F(1, 10)
    assert bounded.path.bound.value == 5
    assert bounded.path.right == ast.LabelRef(bounded.path.right.pos, "done")
    until = props[2].expr
    assert until.kind == "Pmax" and show(until.path.left) == "(s < 3)" and show(until.path.bound) == "k"
    assert show(until.bound.value) == "(1 / 2)"
    glob = props[3].expr
    assert glob.kind == "Pmin" and isinstance(glob.path, ast.Globally) and glob.path.bound.value == 4
    assert isinstance(props[4].expr.path, ast.Next)
    r = props[5].expr
    assert isinstance(r, ast.RewardQuery) and r.reward == "r" and isinstance(r.path, ast.ReachReward)
    cum = props[6].expr
    assert cum.kind == "Rmax" and cum.bound.op == "<=" and isinstance(cum.path, ast.Cumulative)
    assert props[7].expr.kind == "Rmin" and props[7].expr.reward is None
    inst = props[8].expr
    assert inst.reward == 2 and isinstance(inst.path, ast.Unsupported) and "I=k" in inst.path.what
    assert isinstance(props[9].expr.path, ast.Unsupported)
    assert isinstance(props[10].expr, ast.Unsupported) and props[10].expr.what.startswith("S ")
    arith = props[11].expr
    assert arith.op == "+" and arith.left.op == "*" and show(arith.right.path.bound) == "(3 - 1)"
    top = props[12].expr
    assert top.op == "<=" and top.left.op == "*" and top.right.value == 3
    assert props[12].text == "C_S2 * P=? [F s=2] <= 3"


def test_property_file_definitions_are_substituted() -> None:
    model = parse_model("dtmc\nmodule m\n s : [0..3] init 0;\n [] s<3 -> (s'=s+1);\nendmodule\n")
    props = parse_properties("""const int T = 2;
const double bound;
label "goal" = s=T;
formula near = s>=T-1;
P=? [F "goal" & near]; P>=bound [F s=T]
""", model=model)
    assert [p.text for p in props] == ['P=? [F "goal" & near]', "P>=bound [F s=T]"]
    assert show(props[0].expr.path.right) == "((s = 2) & (s >= (2 - 1)))"
    assert show(props[1].expr.bound.value) == "bound"


def test_multi_line_property_inside_brackets() -> None:
    (p,) = parse_properties('P=? [ F\n   s=2 // why\n ]')
    assert p.text == "P=? [ F s=2 ]"


def test_load_properties_reads_a_file(tmp_path: Path) -> None:
    f = tmp_path / "die.props"
    f.write_text('P=? [F "one"]\nR{"coin_flips"}=? [F "done"]\n')
    props = load_properties(f, load_model(DATA / "die.pm"))
    assert len(props) == 2 and props[0].pos.file == str(f)


def test_const_assignments() -> None:
    got = parse_const_assignments("A=1, B=0.5,C=true,\n D=-2e-1 ,E=false")
    assert got == {"A": 1, "B": F(1, 2), "C": True, "D": F(-1, 5), "E": False}
    assert type(got["A"]) is int
    assert parse_const_assignments("") == {}


def test_param_ranges() -> None:
    assert parse_param_ranges("P2,P4") == {"P2": None, "P4": None}
    assert parse_param_ranges("P2=0.06:0.07,P4=0.087:0.88") == {
        "P2": (F(3, 50), F(7, 100)), "P4": (F(87, 1000), F(22, 25))}


@pytest.mark.parametrize(
    ("call", "text", "message"),
    [
        (parse_const_assignments, "A=1,B", "bad constant assignment 'B': expected NAME=VALUE"),
        (parse_const_assignments, "A=1,B=x", "bad value in 'B=x': 'x' is not a number"),
        (parse_const_assignments, "A=1,2=3", "bad constant assignment '2=3': '2' is not a name"),
        (parse_const_assignments, "A=1,A=2", "constant A is given twice"),
        (parse_param_ranges, "P2=0.1", "bad parameter range 'P2=0.1': expected NAME=LOW:HIGH"),
        (parse_param_ranges, "P2=0.5:0.1", "bad parameter range 'P2=0.5:0.1': 0.5 is above 0.1"),
        (parse_param_ranges, "P2=a:0.1", "bad value in 'P2=a:0.1': 'a' is not a number"),
    ],
)
def test_command_line_value_errors_name_the_item(call, text: str, message: str) -> None:
    with pytest.raises(RadrvError) as err:
        call(text)
    assert str(err.value) == message


def test_a_reward_index_that_is_not_a_whole_number_is_a_clear_error_at_its_place() -> None:
    with pytest.raises(RadrvError, match=r"p\.pctl:2:3: reward structure index 1\.5: give a number"):
        parse_properties('P=? [F s=1]\nR{1.5}=? [F s=1]\n', file="p.pctl")
