"""Parse PRISM models and property files (grammar: prism.lark) into the AST of radrv.prism.ast.

Syntax errors become one-line RadrvErrors at file:line:column; semantic checks live in
radrv.prism.semantics and run from ``parse_model`` / ``parse_properties``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from fractions import Fraction
from importlib import resources
from pathlib import Path
from typing import Any

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError
from lark.tree import Meta

from radrv.errors import Pos, RadrvError
from radrv.prism import ast
from radrv.prism.modules import expand_renamed_modules
from radrv.prism.tables import load_parser

_OPENERS = {"LPAR", "LSQB", "LBRACE"}
_CLOSERS = {"RPAR", "RSQB", "RBRACE"}


class _DropNewlines:
    """Post-lexer for models: newlines mean nothing there."""

    always_accept = ("_NL",)

    def process(self, stream: Iterator[Token]) -> Iterator[Token]:
        return (t for t in stream if t.type != "_NL")


class _PropertyNewlines:
    """Post-lexer for property files: a newline outside brackets ends a property."""

    always_accept = ("_NL",)

    def process(self, stream: Iterator[Token]) -> Iterator[Token]:
        depth = 0
        for tok in stream:
            if tok.type in _OPENERS:
                depth += 1
            elif tok.type in _CLOSERS:
                depth = max(0, depth - 1)
            elif tok.type == "_NL" and depth:
                continue
            yield tok


@functools.cache
def _grammar() -> str:
    return resources.files("radrv.prism").joinpath("prism.lark").read_text(encoding="utf-8")


@functools.cache
def _parser(start: str) -> Lark:
    postlex = _DropNewlines() if start == "model" else _PropertyNewlines()
    return load_parser(_grammar(), start, postlex, propagate_positions=True, maybe_placeholders=False)


def _describe(tok: Token) -> str:
    return "end of line" if tok.type == "_NL" else repr(str(tok))


_FRIENDLY = {"IDENT": "an identifier", "NUMBER": "a number", "ESCAPED_STRING": "a string",
             "PRIMED": "a primed variable (x')", "_NL": "end of line", "$END": "end of input"}


def _expected(err: UnexpectedToken, start: str) -> str:
    """', expected ...' when only a few tokens would fit (a missing ';' or ')')."""
    names = {n for n in err.expected if n != "_NL" or start == "properties"}
    if not names or len(names) > 3:
        return ""
    shown = []
    for name in names:
        if name in _FRIENDLY:
            shown.append(_FRIENDLY[name])
            continue
        pattern = _parser(start).get_terminal(name).pattern
        shown.append(f"'{pattern.value}'" if pattern.type == "str" else name.lower())
    return ", expected " + " or ".join(sorted(shown))


def _syntax_error(err: UnexpectedInput, file: str | None, start: str) -> RadrvError:
    line, column = getattr(err, "line", 0) or 0, getattr(err, "column", 0) or 0
    if isinstance(err, UnexpectedCharacters):
        return RadrvError(f"syntax error: unexpected character {err.char!r}", Pos(line, column, file))
    if isinstance(err, UnexpectedToken):
        tok = err.token
        hint = _expected(err, start)
        if tok.type == "$END":
            where = Pos(line or 1, column or 1, file)
            return RadrvError(f"syntax error: unexpected end of input{hint}", where)
        return RadrvError(f"syntax error: unexpected {_describe(tok)}{hint}", Pos(tok.line, tok.column, file))
    if isinstance(err, UnexpectedEOF):
        return RadrvError("syntax error: unexpected end of input", Pos(line or 1, column or 1, file))
    return RadrvError("syntax error", Pos(line, column, file))


def _number(text: str) -> int | Fraction:
    """PRISM literals: digits only is an int, anything with '.' or an exponent a double (exact)."""
    if any(c in text for c in ".eE"):
        return Fraction(text)
    return int(text)


def _unquote(tok: Token) -> str:
    return str(tok)[1:-1]


_TYPES_OF_MODEL = {"dtmc": "dtmc", "probabilistic": "dtmc"}
BALANCED_AT = 32  # operators in one chain from which it is built as a balanced tree


@v_args(meta=True)
class _ToAst(Transformer):
    """Lark tree -> AST nodes; each node gets the position of its first token."""

    def __init__(self, file: str | None) -> None:
        super().__init__()
        self.file = file

    def _pos(self, meta: Meta) -> Pos:
        return Pos(meta.line, meta.column, self.file)

    def _tpos(self, tok: Token) -> Pos:
        return Pos(tok.line, tok.column, self.file)

    # -- expressions
    def number(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Literal(self._pos(meta), _number(str(ch[0])))

    def true(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Literal(self._pos(meta), True)

    def false(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Literal(self._pos(meta), False)

    def ident(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Ident(self._pos(meta), str(ch[0]))

    def label_ref(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.LabelRef(self._pos(meta), _unquote(ch[0]))

    def minus(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unary(self._pos(meta), "-", ch[0])

    def power(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Call(self._pos(meta), "pow", (ch[0], ch[1]))

    def not_(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unary(self._pos(meta), "!", ch[0])

    def binary(self, meta: Meta, ch: list[Any]) -> Any:
        left, op, right = ch
        return ast.Binary(self._pos(meta), str(op.children[0]), left, right)

    def _bin(op: str) -> Callable[[Any, Meta, list[Any]], ast.Expr]:
        def build(self: Any, meta: Meta, ch: list[Any]) -> ast.Expr:
            return ast.Binary(self._pos(meta), op, ch[0], ch[1])

        return build

    iff = _bin("<=>")
    implies = _bin("=>")
    del _bin

    def disj(self, meta: Meta, ch: list[Any]) -> Any:
        return self._chain(meta, ch[0], [("|", e) for e in ch[1:]])

    def conj(self, meta: Meta, ch: list[Any]) -> Any:
        return self._chain(meta, ch[0], [("&", e) for e in ch[1:]])

    def sum(self, meta: Meta, ch: list[Any]) -> Any:
        return self._chain(meta, ch[0], [(str(op.children[0]), e) for op, e in zip(ch[1::2], ch[2::2],
                                                                                   strict=True)])

    product = sum

    def _chain(self, meta: Meta, first: ast.Expr, rest: list[tuple[str, ast.Expr]]) -> ast.Expr:
        """``first op1 e1 op2 e2 ...``: left-associative as PRISM reads it; a chain of
        ``BALANCED_AT`` or more is built as a balanced tree of the same value (``a - b`` as
        ``a + -b``, ``a / b`` as ``a * (1/b)``: exact arithmetic does not care how a sum is
        grouped), so that no later walk over it recurses deeper than its logarithm."""
        pos = self._pos(meta)
        if len(rest) < BALANCED_AT:
            out = first
            for op, right in rest:
                out = ast.Binary(pos, op, out, right)
            return out
        one = ast.Literal(pos, 1)
        inverse = {"-": lambda e: ast.Unary(e.pos, "-", e), "/": lambda e: ast.Binary(e.pos, "/", one, e)}
        terms = [first] + [inverse[op](e) if op in inverse else e for op, e in rest]
        ops = {op for op, _ in rest}  # one rule's: {+, -}, {*, /}, {&} or {|}
        join = "+" if ops & {"+", "-"} else "*" if ops & {"*", "/"} else ops.pop()
        while len(terms) > 1:
            terms = [ast.Binary(pos, join, *terms[i:i + 2]) if i + 1 < len(terms) else terms[i]
                     for i in range(0, len(terms), 2)]
        return terms[0]

    def ite(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Ite(self._pos(meta), ch[0], ch[1], ch[2])

    def call(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Call(self._pos(meta), str(ch[0].children[0]), tuple(ch[1:]))

    # -- queries
    def ask(self, meta: Meta, ch: list[Any]) -> Any:
        return None

    def compare(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Bound(str(ch[0].children[0]), ch[1])

    def prob_query(self, meta: Meta, ch: list[Any]) -> Any:
        kind, bound, path = ch
        return ast.ProbQuery(self._pos(meta), str(kind.children[0]), path, bound)

    def reward_query(self, meta: Meta, ch: list[Any]) -> Any:
        kind = str(ch[0].children[0])
        reward: str | int | None = None
        rest = ch[1:]
        if rest and isinstance(rest[0], Tree) and rest[0].data == "reward_index":
            tok = rest[0].children[0]
            reward = _unquote(tok) if tok.type == "ESCAPED_STRING" else int(str(tok))
            rest = rest[1:]
        if rest and isinstance(rest[0], Tree) and rest[0].data == "minmax":
            kind = "R" + str(rest[0].children[0])
            rest = rest[1:]
        bound, path = rest
        return ast.RewardQuery(self._pos(meta), kind, reward, path, bound)

    def steady_query(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unsupported(self._pos(meta), "S (steady-state) query")

    def time_bound(self, meta: Meta, ch: list[Any]) -> Any:
        op, value = str(ch[0].children[0]), ch[1]
        if op == "<":  # discrete time: F<k is F<=k-1
            return ast.Binary(value.pos, "-", value, ast.Literal(value.pos, 1))
        return value

    def eventually(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Until(self._pos(meta), None, ch[-1], ch[0] if len(ch) == 2 else None)

    def globally(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Globally(self._pos(meta), ch[-1], ch[0] if len(ch) == 2 else None)

    def next(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Next(self._pos(meta), ch[0])

    def until(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Until(self._pos(meta), ch[0], ch[-1], ch[1] if len(ch) == 3 else None)

    def reach_reward(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.ReachReward(self._pos(meta), ch[0])

    def cumulative(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Cumulative(self._pos(meta), ch[0])

    def total_reward(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unsupported(self._pos(meta), "C (total reward)")

    def instantaneous(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unsupported(self._pos(meta), "I=k (instantaneous reward)")

    def steady_reward(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unsupported(self._pos(meta), "S (steady-state reward)")

    # -- declarations
    def model_type(self, meta: Meta, ch: list[Any]) -> Any:
        word = str(ch[0])
        if word not in _TYPES_OF_MODEL:
            raise RadrvError(f"only DTMC models are supported, not '{word}'", self._pos(meta))
        return ("type", _TYPES_OF_MODEL[word], self._pos(meta))

    def constant(self, meta: Meta, ch: list[Any]) -> Any:
        ctype = "int"  # an untyped constant is an int in PRISM
        if isinstance(ch[0], Tree):
            ctype = str(ch[0].children[0])
            ch = ch[1:]
        name = ch[0]
        value = ch[1] if len(ch) > 1 else None
        return ast.Constant(str(name), ctype, value, self._tpos(name))

    def formula_def(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Formula(str(ch[0]), ch[1], self._tpos(ch[0]))

    def label_def(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Label(_unquote(ch[0]), ch[1], self._tpos(ch[0]))

    def int_var(self, meta: Meta, ch: list[Any]) -> Any:
        name = ch[0]
        return ast.Variable(str(name), "int", ch[1], ch[2], ch[3] if len(ch) > 3 else None, self._tpos(name))

    def bool_var(self, meta: Meta, ch: list[Any]) -> Any:
        name = ch[0]
        return ast.Variable(str(name), "bool", None, None, ch[1] if len(ch) > 1 else None, self._tpos(name))

    def global_var(self, meta: Meta, ch: list[Any]) -> Any:
        return ("global", ch[0])

    def init_block(self, meta: Meta, ch: list[Any]) -> Any:
        return ("init", ch[0], self._pos(meta))

    def assignment(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Assignment(str(ch[0])[:-1], ch[1], self._tpos(ch[0]))

    def assignments(self, meta: Meta, ch: list[Any]) -> Any:
        return tuple(ch)

    def no_assignment(self, meta: Meta, ch: list[Any]) -> Any:
        return ()

    def update(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Update(ch[0], ch[1], self._pos(meta))

    def sure_update(self, meta: Meta, ch: list[Any]) -> Any:
        pos = self._pos(meta)
        return ast.Update(ast.Literal(pos, 1), ch[0], pos)

    def updates(self, meta: Meta, ch: list[Any]) -> Any:
        return tuple(ch)

    def no_update(self, meta: Meta, ch: list[Any]) -> Any:
        pos = self._pos(meta)
        return (ast.Update(ast.Literal(pos, 1), (), pos),)

    def command(self, meta: Meta, ch: list[Any]) -> Any:
        action = None
        if isinstance(ch[0], Token):
            action, ch = str(ch[0]), ch[1:]
        return ast.Command(action, ch[0], ch[1], self._pos(meta))

    def module(self, meta: Meta, ch: list[Any]) -> Any:
        name = ch[0]
        variables = tuple(c for c in ch[1:] if isinstance(c, ast.Variable))
        commands = tuple(c for c in ch[1:] if isinstance(c, ast.Command))
        return ast.Module(str(name), variables, commands, self._tpos(name))

    def renaming(self, meta: Meta, ch: list[Any]) -> Any:
        return (str(ch[0]), str(ch[1]), self._tpos(ch[0]))

    def renamed_module(self, meta: Meta, ch: list[Any]) -> Any:
        return ("renamed", str(ch[0]), str(ch[1]), tuple(ch[2:]), self._tpos(ch[0]), self._tpos(ch[1]))

    def state_reward(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.RewardItem(None, ch[0], ch[1], self._pos(meta))

    def transition_reward(self, meta: Meta, ch: list[Any]) -> Any:
        action = ""
        if isinstance(ch[0], Token):
            action, ch = str(ch[0]), ch[1:]
        return ast.RewardItem(action, ch[0], ch[1], self._pos(meta))

    def reward_struct(self, meta: Meta, ch: list[Any]) -> Any:
        name = None
        if ch and isinstance(ch[0], Token):
            name, ch = _unquote(ch[0]), ch[1:]
        return ast.RewardStruct(name, tuple(ch), self._pos(meta))

    def model(self, meta: Meta, ch: list[Any]) -> Any:
        return list(ch)

    # -- property files
    def property(self, meta: Meta, ch: list[Any]) -> Any:
        if len(ch) == 2:
            return ("property", _unquote(ch[0]), ch[1], self._pos(meta))
        return ("property", None, ch[0], self._pos(meta))

    def properties(self, meta: Meta, ch: list[Any]) -> Any:
        return list(ch)


def _parse_tree(text: str, start: str, file: str | None) -> Tree:
    try:
        return _parser(start).parse(text)
    except UnexpectedInput as err:
        raise _syntax_error(err, file, start) from None


def _to_ast(tree: Tree, file: str | None) -> Any:
    """The AST of a parse tree (a RadrvError raised while building it comes out as itself)."""
    try:
        return _ToAst(file).transform(tree)
    except VisitError as err:
        if isinstance(err.orig_exc, RadrvError):
            raise err.orig_exc from None
        raise


def _assemble_model(items: list, text: str, file: str | None) -> ast.Model:
    parts: dict[str, list] = {k: [] for k in ("constants", "formulas", "labels", "globals", "rewards")}
    modules: list = []
    model_type: str | None = None
    init: ast.Expr | None = None
    for item in items:
        if isinstance(item, ast.Constant):
            parts["constants"].append(item)
        elif isinstance(item, ast.Formula):
            parts["formulas"].append(item)
        elif isinstance(item, ast.Label):
            parts["labels"].append(item)
        elif isinstance(item, ast.RewardStruct):
            parts["rewards"].append(item)
        elif isinstance(item, ast.Module) or item[0] == "renamed":
            modules.append(item)
        elif item[0] == "global":
            parts["globals"].append(item[1])
        elif item[0] == "type":
            if model_type is not None:
                raise RadrvError("model type given twice", item[2])
            model_type = item[1]
        elif item[0] == "init":
            if init is not None:
                raise RadrvError("second init...endinit block", item[2])
            init = item[1]
    if model_type is None:
        raise RadrvError("missing model type: the model must say 'dtmc'", Pos(1, 1, file))
    return ast.Model(
        type=model_type,
        constants=tuple(parts["constants"]),
        formulas=tuple(parts["formulas"]),
        labels=tuple(parts["labels"]),
        globals=tuple(parts["globals"]),
        modules=expand_renamed_modules(modules, tuple(parts["formulas"])),
        rewards=tuple(parts["rewards"]),
        init=init,
        file=file,
        source=text,
    )


@functools.lru_cache(maxsize=16)
def parse_model(text: str, file: str | None = None) -> ast.Model:
    """Parse and check a PRISM DTMC model; renamed modules come back expanded. The same text is
    parsed once per process (the tree is immutable): a verifier reads its model for each role."""
    from radrv.prism.semantics import check_model

    model = _assemble_model(_to_ast(_parse_tree(text, "model", file), file), text, file)
    check_model(model)
    return model


def _normalise(text: str) -> str:
    lines = [line.split("//", 1)[0] for line in text.splitlines()]
    return " ".join(" ".join(lines).split())


def _source_span(text: str, node_pos: Pos, end: tuple[int, int]) -> str:
    lines = text.splitlines()
    (sl, sc), (el, ec) = (node_pos.line, node_pos.column), end
    if sl == el:
        return lines[sl - 1][sc - 1 : ec - 1]
    chunk = [lines[sl - 1][sc - 1 :], *lines[sl : el - 1], lines[el - 1][: ec - 1]]
    return "\n".join(chunk)


def parse_properties(
    text: str, file: str | None = None, model: ast.Model | None = None
) -> list[ast.Property]:
    """Parse a property file; its ``const``/``label``/``formula`` definitions are substituted in.

    With ``model`` given, identifiers and labels are checked against it (and the file's own
    definitions). Constants the file declares without a value stay as identifiers: they must be
    given with --const when checking.
    """
    from radrv.prism.semantics import check_properties

    tree = _parse_tree(text, "properties", file)
    spans = {}
    for sub in tree.children:
        if isinstance(sub, Tree) and sub.data == "property":
            expr_tree = sub.children[-1]
            meta = expr_tree.meta if isinstance(expr_tree, Tree) else None
            if meta is not None and not meta.empty:
                spans[(sub.meta.line, sub.meta.column)] = (
                    meta.line, meta.column, meta.end_line, meta.end_column)
            else:
                tok = expr_tree
                spans[(sub.meta.line, sub.meta.column)] = (
                    tok.line, tok.column, tok.end_line, tok.end_column)  # type: ignore[union-attr]
    items = _to_ast(tree, file)
    props: list[tuple[str | None, str, ast.Expr, Pos]] = []
    definitions: list[ast.Constant | ast.Label | ast.Formula] = []
    for item in items:
        if isinstance(item, tuple) and item[0] == "property":
            _, name, expr, pos = item
            sl, sc, el, ec = spans[(pos.line, pos.column)]
            written = _source_span(text, Pos(sl, sc), (el, ec))
            props.append((name, _normalise(written), expr, pos))
        else:
            definitions.append(item)
    return check_properties(props, definitions, model, file)


def _read(path: Path, what: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise RadrvError(f"cannot read {what} file {path}: {err.strerror}") from None
    except UnicodeDecodeError:
        raise RadrvError(f"cannot read {what} file {path}: it is not UTF-8 text") from None


def load_model(path: str | Path) -> ast.Model:
    """Read and parse a model file; errors name the file."""
    return parse_model(_read(Path(path), "model"), str(path))


def load_properties(path: str | Path, model: ast.Model | None = None) -> list[ast.Property]:
    """Read and parse a property file against ``model``."""
    return parse_properties(_read(Path(path), "property"), str(path), model)
