"""The fast parser against lark's, the reference: on every input the same items (positions and
property spans included) or it gives up, and then lark parses or reports as it always did.

Inputs: every model and property file we have, every string in the test suite that lark reads as a
model or a property file, random expressions and property files, and random token edits of the
models (most of them syntax errors: there the fast parser must give up, never read more than lark).
"""

from __future__ import annotations

import ast as pyast
import json
import random
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from lark import Token
from radrv.errors import RadrvError
from radrv.prism import fast_parser, lark_parser, parse_model, parse_properties
from radrv.prism.tokenizer import KEYWORDS, tokenize

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
MODEL_DIRS = [ROOT / "tests" / "data", ROOT / "shared" / "radrv" / "data" / "models", SHARED / "benchmarks"]
PAPER_MODEL = SHARED / "paper" / "appendix-a-snag-model.pm"
MODELS = sorted({p for d in MODEL_DIRS for p in d.glob("*.pm")} | {PAPER_MODEL})
PROPERTY_FILES = sorted((ROOT / "shared" / "radrv" / "data" / "models").glob("*.pctl"))
INDEXES = [ROOT / "tests" / "data" / "benchmarks-index.json", SHARED / "benchmarks" / "index.json"]


def reference(text: str, start: str) -> tuple[str, Any]:
    """lark's items, or how it failed: ("error", message) for a syntax error, ("crash", type) else."""
    try:
        return "items", lark_parser.parse(text, start, "f")
    except RadrvError as err:
        return "error", str(err)
    except Exception as err:  # what lark does with R{1.5}: the fast parser must leave it alone
        return "crash", type(err).__name__


def fast(text: str, start: str) -> tuple[str, Any]:
    try:
        return "items", fast_parser.parse(text, start, "f")
    except fast_parser.Unparsed:
        return "unparsed", None


def reads_a_keyword_as_a_name(text: str, start: str) -> bool:
    """lark parses ``text`` with a grammar keyword as an identifier (which the fast parser leaves to lark)."""
    tree = lark_parser.lark_parser(start).parse(text)
    return any(tree.scan_values(lambda v: isinstance(v, Token) and v.type == "IDENT" and v in KEYWORDS))


def agree(text: str, start: str) -> str:
    """Assert the fast parser agrees with lark on ``text``; say how ("same", "error", "left")."""
    ref, mine = reference(text, start), fast(text, start)
    if ref[0] == "items" and mine[0] == "items":
        assert mine[1] == ref[1], text
        return "same"
    assert mine[0] == "unparsed", f"the fast parser read what lark refuses ({ref}):\n{text}"
    if ref[0] == "items":
        assert reads_a_keyword_as_a_name(text, start), f"the fast parser gave up on what lark reads:\n{text}"
        return "left"
    return "error"


def files() -> Iterator[tuple[Path, str]]:
    for path in MODELS:
        if path.exists():
            yield path, "model"
    for path in PROPERTY_FILES:
        yield path, "properties"


@pytest.mark.parametrize(("path", "start"), list(files()), ids=lambda v: getattr(v, "name", v))
def test_every_model_and_property_file_parses_to_lark_s_items(path: Path, start: str) -> None:
    text = path.read_text(encoding="utf-8")
    mine = fast(text, start)
    assert mine[0] == "items", "the fast parser gave up"
    assert mine == reference(text, start)


def test_every_benchmark_property_parses_to_lark_s_items() -> None:
    props = [p for index in INDEXES if index.exists() for entry in json.loads(index.read_text())
             for p in entry["properties"]]
    assert len(props) > 20
    for text in props:
        assert fast(text, "properties") == reference(text, "properties"), text


def _strings(path: Path) -> Iterator[str]:
    """The string constants of a test module, with ``A + "..."`` folded where A is a module string."""
    tree = pyast.parse(path.read_text(encoding="utf-8"))
    names: dict[str, str] = {}

    def fold(node: pyast.AST) -> str | None:
        if isinstance(node, pyast.Constant) and isinstance(node.value, str):
            return node.value
        if isinstance(node, pyast.Name):
            return names.get(node.id)
        if isinstance(node, pyast.BinOp) and isinstance(node.op, pyast.Add):
            left, right = fold(node.left), fold(node.right)
            return None if left is None or right is None else left + right
        return None

    for node in tree.body:
        target = node.targets[0] if isinstance(node, pyast.Assign) and len(node.targets) == 1 else None
        if isinstance(target, pyast.Name) and (value := fold(node.value)) is not None:
            names[target.id] = value
    for node in pyast.walk(tree):
        value = fold(node) if isinstance(node, pyast.Constant | pyast.BinOp) else None
        if value:
            yield value


def test_the_test_suite_s_inline_models_and_properties_parse_alike() -> None:
    texts = {s for path in sorted((ROOT / "tests").glob("test_*.py")) for s in _strings(path)}
    outcomes = {"model": {"same": 0, "error": 0, "left": 0}, "properties": {"same": 0, "error": 0, "left": 0}}
    for text in sorted(texts):
        for start in ("model", "properties"):
            outcomes[start][agree(text, start)] += 1
    assert outcomes["model"]["same"] > 50 and outcomes["properties"]["same"] > 500, outcomes


# -- random expressions and property files -----------------------------------------------------------

NAMES = ["a", "b", "s", "x1", "_t", "N"]
KEYWORD_NAMES = ["F", "U", "init", "C"]  # names lark may read as keywords: the fast parser leaves them
NUMBERS = ["0", "3", "12", "0.5", "1e-3", "2.5E2", "007"]
OPS = ["=>", "<=>", "|", "&", "=", "!=", "<", "<=", ">", ">=", "+", "-", "*", "/", "^"]
FUNCS = ["min", "max", "floor", "ceil", "round", "pow", "mod", "log"]


class Gen:
    """Random text in (and sometimes just outside) PRISM's expression language."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    def sp(self) -> str:
        return self.rng.choice(["", " ", " ", "  ", "\t", " // c\n ", "\n"])

    def atom(self) -> str:
        r = self.rng
        pick = r.random()
        if pick < 0.35:
            return r.choice(NAMES if r.random() < 0.97 else KEYWORD_NAMES)
        if pick < 0.6:
            return r.choice(NUMBERS)
        if pick < 0.7:
            return r.choice(["true", "false"])
        return r.choice(['"done"', '"a b"', '"q\\"x"', '"init"'])

    def expr(self, depth: int) -> str:
        r, sp = self.rng, self.sp
        if depth <= 0 or r.random() < 0.2:
            return self.atom()
        pick = r.random()
        if pick < 0.45:
            ops = [r.choice(OPS) for _ in range(r.choice([1, 1, 2, 3]))]
            parts = [self.expr(depth - 1)]
            for op in ops:
                parts += [sp() + op + sp(), self.expr(depth - 1)]
            return "".join(parts)
        if pick < 0.55:
            return r.choice(["-", "!", "- ", "!!"]) + self.expr(depth - 1)
        if pick < 0.65:
            cond, then, other = (self.expr(depth - 1) for _ in range(3))
            return f"{cond}{sp()}?{sp()}{then}{sp()}:{sp()}{other}"
        if pick < 0.75:
            return "(" + sp() + self.expr(depth - 1) + sp() + ")"
        if pick < 0.85:
            args = ", ".join(self.expr(depth - 1) for _ in range(r.choice([1, 2, 2, 3])))
            return f"{r.choice(FUNCS)}{sp()}({args})"
        return self.query(depth - 1)

    def bound(self, depth: int) -> str:
        return self.rng.choice(["=?", "=? ", ">=0.5", "<" + self.expr(1), "<= " + self.expr(depth)])

    def step(self, depth: int) -> str:
        return self.rng.choice(["", "", "<=3", "<" + self.expr(depth), "<=T-1 ", "<=T -x>0"])

    def query(self, depth: int) -> str:
        r, e = self.rng, self.expr
        kind = r.choice(["P", "Pmin", "Pmax", "R", "R{\"r\"}", "R{2}", "Rmax", "R{\"r\"}min", "S"])
        if kind == "S":
            return f"S{self.bound(depth)} [{e(depth)}]"
        if kind.startswith("R"):
            path = r.choice([f"F {e(depth)}", "C<=4", "C", "I=3", "S", f"C<={e(1)}"])
        else:
            path = r.choice([f"F{self.step(depth)} {e(depth)}", f"G{self.step(depth)} {e(depth)}",
                             f"X {e(depth)}", f"{e(depth)} U{self.step(depth)} {e(depth)}"])
        return f"{kind}{self.bound(depth)} [{self.sp()}{path}{self.sp()}]"

    def property_file(self) -> str:
        r, e = self.rng, self.expr
        lines = []
        for _ in range(r.choice([1, 2, 3])):
            pick = r.random()
            if pick < 0.1:
                lines.append(f"const {r.choice(['', 'int ', 'double '])}T{r.choice(['', ' = ' + e(1)])};")
            elif pick < 0.15:
                lines.append(f'label "l" = {e(2)};')
            elif pick < 0.2:
                lines.append(f"formula f = {e(2)};")
            else:
                name = r.choice(["", "", '"p": ', '"p" :'])
                lines.append(name + e(4) + r.choice(["", ";", " ;"]))
        return r.choice(["\n", "\n\n", ";\n", "\r\n"]).join(lines)


def test_random_expressions_parse_alike() -> None:
    seen = {"same": 0, "error": 0, "left": 0}
    for seed in range(2500):
        gen = Gen(seed)
        seen[agree(gen.expr(5), "properties")] += 1
    assert seen["same"] > 800 and seen["error"] > 200, seen


def test_random_property_files_parse_alike() -> None:
    seen = {"same": 0, "error": 0, "left": 0}
    for seed in range(1500):
        seen[agree(Gen(10_000 + seed).property_file(), "properties")] += 1
    assert seen["same"] > 300 and seen["error"] > 100, seen


@pytest.mark.parametrize(
    "text",
    ["a => b => c", "a <=> b <=> c", "a = b != c", "a < b <= c", "-2^2", "2^3^-4", "-a^b*c", "!a = b",
     "!!a & b | c", "a ? b : c ? d : e", "(a) & b", "((a & b))", "((a) & (b))", "a & !(b) | (c)",
     "- - a", "a - -b", "min(a, b)^2", "(P=? [F a])", "P=? [F<=T -x a>0]", "P=? [F<3 a]",
     "P>=0.1 [ (a) U<=(k) (b) ]", "R{\"r\"}max<=3 [C<=k]", "R{3}=? [F a]", "C_S2 * P=? [F s=2] <= 3",
     "10 * P=? [F s=2] + P=? [F<3 s=1]", " + ".join(f"x{i}" for i in range(40)),
     " - ".join(f"x{i}" for i in range(40)), " & ".join(f"x{i}" for i in range(33)),
     " / ".join(f"x{i}" for i in range(64)), " => ".join(f"x{i}" for i in range(40))],
)
def test_precedence_associativity_and_positions_as_lark(text: str) -> None:
    assert agree(text, "properties") == "same"


# -- random edits of the models --------------------------------------------------------------------

VOCABULARY = ["(", ")", "[", "]", "{", "}", ";", ":", ",", "..", "->", "+", "-", "&", "=", "'", "?", "<=",
              "x", "x'", "1", "0.5", '"s"', "true", "init", "endmodule", "module", "rewards", "F", "\n"]


def _edited(text: str, rng: random.Random) -> str:
    """``text`` with one or two random token edits: most break it, some (parentheses, a minus, a
    keyword for a name) keep it a model."""
    tokens = tokenize(text, newlines=False)
    assert tokens is not None
    words = [t[1] for t in tokens[:-1]]
    for _ in range(rng.choice([1, 1, 2])):
        at = rng.randrange(len(words))
        pick = rng.random()
        if pick < 0.2:
            del words[at]
        elif pick < 0.4:
            words.insert(at, rng.choice(VOCABULARY))
        elif pick < 0.5 and at + 1 < len(words):
            words[at], words[at + 1] = words[at + 1], words[at]
        elif pick < 0.6:
            words[at] = rng.choice(VOCABULARY)
        elif words[at][:1].isalnum() and rng.random() < 0.3:  # a keyword for a name (or another keyword)
            words[at] = rng.choice(["F", "U", "init"])
        elif words[at][:1].isalnum():
            words[at] = rng.choice(["(", "- ", "((-"]) + words[at] + rng.choice([")", "))", "^2"])
    return " ".join(words)


def test_random_edits_of_the_models_parse_alike() -> None:
    rng = random.Random(7)
    sources = [p.read_text() for p in MODELS if p.exists() and p.stat().st_size < 3000]
    seen = {"same": 0, "error": 0, "left": 0}
    for _ in range(600):
        seen[agree(_edited(rng.choice(sources), rng), "model")] += 1
    assert seen["same"] > 100 and seen["error"] > 200 and seen["left"], seen


@pytest.mark.parametrize("op", sorted({*OPS, "?", ":", "", "(", "[", '"b"'}))
def test_a_string_after_rewards_is_a_name_or_a_guard_as_lark_has_it(op: str) -> None:
    """After ``rewards``, lark's LALR table takes the string as a name unless the next token can only
    continue a guard (``-`` could start an item: the shift wins)."""
    for rest in ("1 : 2;", "x : 2;", "(x) : 2;", "[a] true : 1;"):
        agree(f'dtmc\nrewards "a" {op} {rest}\nendrewards\n', "model")


@pytest.mark.parametrize(
    ("source", "start"),
    [("dtmc\nmodule m\n  s : [0..2] init 0;\n  [] s=0 -> (s'=1)\nendmodule", "model"),
     ("dtmc\nformula F = 1;\nmodule m\n s : [0..1];\n [] F=1 -> true;\nendmodule", "model"),
     ("P=? [F s=2", "properties"), ("R{1.5}=? [F s=2]", "properties"),
     ("(" * 400 + "a" + ")" * 400, "properties")],
)
def test_what_the_fast_parser_leaves_to_lark(source: str, start: str) -> None:
    """Syntax errors, keywords as names, a reward index lark cannot read, nesting deeper than recursion."""
    assert fast(source, start)[0] == "unparsed"


def test_syntax_errors_are_lark_s_messages() -> None:
    with pytest.raises(RadrvError) as err:
        parse_model("dtmc\nmodule m\n  s : [0..2] init 0;\n  [] s=0 -> (s'=1)\nendmodule", "m.pm")
    assert str(err.value) == "m.pm:5:1: syntax error: unexpected 'endmodule', expected '&' or '+' or ';'"
    with pytest.raises(RadrvError) as err:
        parse_properties("P=? [F s=2]\nP=? [F s=2 +]", "p.props")
    assert str(err.value) == "p.props:2:13: syntax error: unexpected ']'"
    model = parse_model("dtmc\nformula F = 1;\nmodule m\n s : [0..1];\n [] F=1 -> true;\nendmodule")
    assert model.formulas[0].name == "F"  # left to lark, read by it


def _imports_lark(code: str) -> bool:
    probe = f"import sys\n{code}\nprint('lark' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    return done.stdout.strip() == "True"


def test_lark_is_imported_only_for_what_the_fast_parser_leaves() -> None:
    model = "shared/radrv/data/models/rad_snag.pm"
    parse = f"from radrv.prism import load_model, load_properties\nm = load_model({model!r})\n"
    assert not _imports_lark(parse + "load_properties('shared/radrv/data/models/rad_snag.pctl', m)")
    assert _imports_lark(parse + "from radrv.prism import parse_properties\ntry:\n"
                         "    parse_properties('P=? [F s=2', None, m)\nexcept Exception:\n    pass")
