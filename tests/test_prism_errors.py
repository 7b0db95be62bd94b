"""Malformed models and properties: one line, the exact message, at file:line:column."""

from __future__ import annotations

import warnings

import pytest
from radrv.errors import RadrvError
from radrv.prism import build_dtmc, load_model, load_properties, parse_model, parse_properties

HEAD = "dtmc\nmodule m\n  s : [0..2] init 0;\n"


def model_error(source: str) -> str:
    with pytest.raises(RadrvError) as err:
        parse_model(source, "m.pm")
    return str(err.value)


def build_error(source: str, constants: dict | None = None) -> str:
    model = parse_model(source, "m.pm")
    with pytest.raises(RadrvError) as err, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        build_dtmc(model, constants or {})
    return str(err.value)


MODEL_ERRORS = [
    (HEAD + "  [] s=0 -> (s'=1)\nendmodule",
     "m.pm:5:1: syntax error: unexpected 'endmodule', expected '&' or '+' or ';'"),
    (HEAD + "  [] s=0 -> (s'=1) # ;\nendmodule", "m.pm:4:20: syntax error: unexpected character '#'"),
    (HEAD + "  [] s=0 -> (s'=1);\n",
     "m.pm:4:19: syntax error: unexpected end of input, expected '[' or 'endmodule'"),
    (HEAD + "  [] s=q -> (s'=1);\nendmodule", "m.pm:4:8: undefined identifier q"),
    (HEAD + "  s : bool;\nendmodule", "m.pm:4:3: duplicate variable name s (already defined at 3:3)"),
    ("dtmc\nconst int N = 1;\nconst double N = 2;\nmodule m\n s:[0..1];\nendmodule",
     "m.pm:3:14: duplicate constant name N (already defined at 2:11)"),
    (HEAD + "endmodule\nmodule m\n  t : bool;\nendmodule",
     "m.pm:5:8: duplicate module name m (already defined at 2:8)"),
    (HEAD + "  [] s+1 -> (s'=1);\nendmodule", "m.pm:4:6: type error: a guard must be bool, not int"),
    (HEAD + "  [] s=true -> (s'=1);\nendmodule",
     "m.pm:4:8: type error: cannot compare int with bool using '='"),
    (HEAD + "  [] s=0 & 2 -> (s'=1);\nendmodule",
     "m.pm:4:12: type error: the right operand of '&' must be bool, not int"),
    (HEAD + "  [] s=0 -> (s'=s/2);\nendmodule",
     "m.pm:4:17: type error: variable s is int but is assigned a double"),
    (HEAD + "  [] s=0 -> (q'=1);\nendmodule", "m.pm:4:14: unknown variable q in update"),
    (HEAD + "  [] s=0 -> (t'=true);\nendmodule\nmodule n\n  t : bool;\nendmodule",
     "m.pm:4:14: module m cannot assign variable t of module n"),
    (HEAD + "  [] s=0 -> (s'=1)&(s'=2);\nendmodule", "m.pm:4:21: variable s is assigned twice in one update"),
    ("dtmc\nmodule m\n  s : [0..2] init 0;\n  t : [0..s];\nendmodule",
     "m.pm:4:11: the bounds of variable t must be constant, but use s"),
    ("dtmc\nconst int N = s;\nmodule m\n  s : [0..2] init 0;\nendmodule",
     "m.pm:2:15: constant N cannot depend on variable s"),
    ("dtmc\nformula f = f+1;\nconst int N = f;\nmodule m\n  s : [0..2] init 0;\nendmodule",
     "m.pm:2:13: formula f refers to itself"),
    ("dtmc\nconst int N = 0.5;\nmodule m\n  s : [0..2] init 0;\nendmodule",
     "m.pm:2:15: type error: constant N is int but its value is double"),
    ("mdp\nmodule m\n  s : [0..2] init 0;\nendmodule", "m.pm:1:1: only DTMC models are supported, not 'mdp'"),
    ("module m\n  s : [0..2] init 0;\nendmodule", "m.pm:1:1: missing model type: the model must say 'dtmc'"),
    (HEAD + "  [] s=0 -> true:(s'=1);\nendmodule",
     "m.pm:4:13: type error: a probability must be int or double, not bool"),
    ("dtmc\nformula a = b+1;\nformula b = a;\nmodule m\n s:[0..1];\n [] a=1 -> true;\nendmodule",
     "m.pm:3:13: formula a refers to itself"),
    (HEAD + '  [] "x" -> true;\nendmodule', 'm.pm:4:6: label "x" can only be used in properties'),
    (HEAD + "endmodule\nmodule n = q [s=t] endmodule", "m.pm:5:12: module n renames unknown module q"),
    ("dtmc\nmodule m\n  s : [0..2];\n  u : bool;\nendmodule\nmodule n = m [s=t] endmodule",
     "m.pm:6:8: module n must rename variable u of module m"),
    ("dtmc\nmodule m\n  s : [0..2] init 0;\nendmodule\ninit s=0 endinit",
     "m.pm:3:19: variable s has an initial value but the model has an init...endinit block"),
    (HEAD + "  [] s=0 -> (s'=min(s));\nendmodule", "m.pm:4:17: min needs at least two arguments"),
    (HEAD + "  [] s=0 -> (s'=mod(s, 0.5));\nendmodule",
     "m.pm:4:24: type error: an argument of mod must be int, not double"),
    (HEAD + "  [] s=0 -> (s'=(s=0 ? 1 : true));\nendmodule",
     "m.pm:4:28: type error: the branches of '? :' are int and bool"),
    (HEAD + 'endmodule\nrewards "r"\n  s=0 : true;\nendrewards',
     "m.pm:6:9: type error: a reward must be int or double, not bool"),
    (HEAD + 'endmodule\nrewards "r"\n  true : 1;\nendrewards\nrewards "r"\n  true : 1;\nendrewards',
     'm.pm:8:1: duplicate reward structure name "r"'),
    (HEAD + 'endmodule\nlabel "a" = true;\nlabel "a" = false;', 'm.pm:6:7: duplicate label name "a"'),
]


def _ids(messages: list[str]) -> list[str]:
    return [m.split(": ", 1)[-1][:40] for m in messages]


@pytest.mark.parametrize(("source", "message"), MODEL_ERRORS, ids=_ids([m for _, m in MODEL_ERRORS]))
def test_model_error(source: str, message: str) -> None:
    assert model_error(source) == message


BUILD_ERRORS = [
    (HEAD + "  [] s=0 -> 0.5:(s'=1) + 0.4:(s'=2);\n  [] s>0 -> true;\nendmodule", None,
     "m.pm:4:3: in state (s=0): probabilities sum to 0.9, not 1"),
    (HEAD + "  [] s=0 -> -0.5:(s'=1) + 1.5:(s'=2);\n  [] s>0 -> true;\nendmodule", None,
     "m.pm:4:3: in state (s=0): negative probability -0.5"),
    (HEAD + "  t : bool init false;\n  [] true -> (s'=s+1);\nendmodule", None,
     "m.pm:5:3: in state (s=2, t=false): update sets s=3, outside its range [0..2]"),
    ("dtmc\nconst int N;\nconst double p;\nconst double unused;\nmodule m\n  s : [0..N] init 0;\n"
     " [] true -> p:(s'=0)+1-p:true;\nendmodule", None,
     "m.pm:2:11: undefined constants N, p: give a value with --const"),
    ("dtmc\nmodule m\n  s : [0..2] init 0;\n [] true -> 1/s:(s'=0)+1-1/s:true;\nendmodule", None,
     "m.pm:4:2: in state (s=0): division by zero"),
    ("dtmc\nconst int N = 0;\nconst double x = 1/N;\nmodule m\n  s : [0..2] init 0;\n"
     " [] true -> x:true;\nendmodule", None, "m.pm:3:18: division by zero"),
    ("dtmc\nconst int N;\nmodule m\n  s : [0..N] init 0;\nendmodule", {"N": "0.5"},
     "constant N is int but was given 0.5"),
    ("dtmc\nconst int N = 1;\nmodule m\n  s : [0..N] init 0;\nendmodule", {"N": 2},
     "m.pm:2:11: constant N is already defined in the model"),
    ("dtmc\nmodule m\n  s : [0..2] init 3;\nendmodule", None,
     "m.pm:3:19: the initial value 3 of s is outside its range [0..2]"),
    (HEAD + "  [] s=1 -> true;\n  [] 1/s>0 -> true;\nendmodule", None,
     "m.pm:5:3: in state (s=0): cannot evaluate the guard: division by zero"),
    (HEAD + "  [] true -> (s'=pow(2, -1));\nendmodule", None,
     "m.pm:4:3: in state (s=0): an int variable cannot take the value 0.5"),
    (HEAD + "  [] true -> log(s, 2):(s'=1) + 1-log(s, 2):true;\nendmodule", None,
     "m.pm:4:3: in state (s=0): log(0, 2) is undefined"),
    ("dtmc\nmodule m\n  a : [0..9999];\n  b : [0..9999];\nendmodule\ninit a=b endinit", None,
     "m.pm:6:6: init...endinit would need 100000000 valuations to be tried; at most 10000000 are supported"),
    ("dtmc\nglobal g : bool;\nmodule m\n  [a] true -> (g'=true);\nendmodule\n"
     "module n\n  [a] true -> (g'=false);\nendmodule", None,
     "m.pm:7:3: in state (g=false): synchronised commands [a] both assign g"),
    ("dtmc\nconst int N;\nmodule m\n  s : [N..2];\nendmodule", {"N": 3},
     "m.pm:4:3: variable s has an empty range [3..2]"),
    ("dtmc\nconst int N = 3000000000;\nmodule m\n  s : [0..N] init 0;\nendmodule", None,
     "m.pm:2:11: constant N is 3000000000, outside PRISM's 32-bit int range [-2147483648..2147483647]"),
    ("dtmc\nmodule m\n  s : [-4294967296..0] init 0;\nendmodule", None,
     "m.pm:3:3: the lower bound of variable s is -4294967296, outside PRISM's 32-bit int range "
     "[-2147483648..2147483647]"),
]


@pytest.mark.parametrize(("source", "constants", "message"), BUILD_ERRORS,
                         ids=_ids([m for _, _, m in BUILD_ERRORS]))
def test_build_error(source: str, constants: dict | None, message: str) -> None:
    assert build_error(source, constants) == message


def test_a_state_explosion_stops_at_the_limit_naming_the_widest_variable() -> None:
    """60 independent coin flips (2^60 states) or one counter to 10^9: an error at the limit, in
    bounded memory, not a build that runs until memory is gone."""
    flips = "dtmc\nmodule m\n" + "".join(f"  b{i} : bool init false;\n" for i in range(60)) + \
        "  [] true -> " + " + ".join(f"1/60:(b{i}'=!b{i})" for i in range(60)) + ";\nendmodule\n"
    counter = ("dtmc\nconst int N = 1000000000;\nmodule m\n  x : [0..N] init 0;\n"
               "  [] x<N -> 0.5:(x'=x+1) + 0.5:true;\n  [] x=N -> true;\nendmodule\n")
    for source, widest in ((flips, "b0 [0..1]"), (counter, "x [0..1000000000]")):
        with pytest.raises(RadrvError) as err:
            build_dtmc(parse_model(source, "m.pm"), {}, max_states=5000)
        message = str(err.value)
        assert "more than 5,000 reachable states" in message and f"the widest {widest}" in message


PROPERTY_MODEL = (HEAD + "  [] s<2 -> (s'=s+1);\nendmodule\n"
                  'label "end" = s=2;\nrewards "r" true : 1; endrewards')
PROPERTY_ERRORS = [
    ("P=? [F s=2", "p.props:1:10: syntax error: unexpected end of input, expected ']'"),
    ("P=? [F s=2]\nP=? [F q=2]", "p.props:2:8: undefined identifier q"),
    ('P=? [F "nope"]', 'p.props:1:8: undefined label "nope"'),
    ('R{"x"}=? [F s=2]', 'p.props:1:1: undefined reward structure "x"'),
    ("R{3}=? [F s=2]", "p.props:1:1: reward structure index 3 out of range 1..1"),
    ("P=? [F s+1]", "p.props:1:8: type error: a path formula's operand must be bool, not int"),
    ("P>=true [F s=2]", "p.props:1:4: type error: a query bound must be int or double, not bool"),
    ("P=? [F<=0.5 s=2]", "p.props:1:9: type error: a step bound must be int, not double"),
    ("P=? [F<=2*s+1 s=2]", "p.props:1:11: a step bound must be constant, but uses variable s"),
    ("R=? [C<=N]", "p.props:1:9: undefined identifier N"),
    ('"a": P=? [F s=2]\n"a": P=? [F s=1]', 'p.props:2:1: duplicate property name "a"'),
    ("P=? [F s=2] & true", "p.props:1:1: type error: the left operand of '&' must be bool, not double"),
    ("E [F s=2]", "p.props:1:3: syntax error: unexpected '['"),
    ('label "end" = s=1;', 'p.props:1:7: duplicate label name "end"'),
]


@pytest.mark.parametrize(("source", "message"), PROPERTY_ERRORS, ids=_ids([m for _, m in PROPERTY_ERRORS]))
def test_property_error(source: str, message: str) -> None:
    model = parse_model(PROPERTY_MODEL, "m.pm")
    with pytest.raises(RadrvError) as err:
        parse_properties(source, "p.props", model)
    assert str(err.value) == message


EVALUATION_MODEL = HEAD + """  [] s<2 -> (s'=s+1);
endmodule
label "ratio" = 2/s > 1;
"""


@pytest.mark.parametrize(
    ("rewards", "props", "message"),
    [
        ("", 'P=? [F "ratio"]', "p.props:1:8: in state (s=0): cannot evaluate: division by zero"),
        ("", "P=? [F mod(2, s-1)=0]", "p.props:1:8: in state (s=0): cannot evaluate: mod(2, -1) needs a "
         "positive divisor"),
        ('rewards "r"\n  true : 1;\n  s<2 : log(s, 2);\nendrewards\n', "R=? [F s=2]",
         "m.pm:9:3: in state (s=0): cannot evaluate the reward: log(0, 2) is undefined"),
    ],
)
def test_evaluation_errors_name_the_place_and_state(rewards: str, props: str, message: str) -> None:
    from radrv.check.engine import Checker

    model = parse_model(EVALUATION_MODEL + rewards, "m.pm")
    (prop,) = parse_properties(props, "p.props", model)
    with pytest.raises(RadrvError) as err, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the deadlock at s=2
        Checker(build_dtmc(model, {})).check(prop)
    assert str(err.value) == message


def test_unreadable_files_are_one_line_errors(tmp_path) -> None:
    binary = tmp_path / "b.pm"
    binary.write_bytes(b"dtmc\xff\xfe")
    with pytest.raises(RadrvError) as err:
        load_model(binary)
    assert str(err.value) == f"cannot read model file {binary}: it is not UTF-8 text"
    with pytest.raises(RadrvError) as err:
        load_properties(tmp_path / "none.props")
    assert str(err.value) == f"cannot read property file {tmp_path / 'none.props'}: No such file or directory"
