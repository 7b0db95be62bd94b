"""The reference parser: lark's LALR(1) parser of prism.lark, and the error reporter.

radrv.prism.fast_parser reads every input that parses; this parser is imported only when that one
gives up (a syntax error, or a construct it leaves to the grammar), so that every syntax error
comes from the grammar itself as a one-line RadrvError at file:line:column. It returns the same
items as the fast parser (see radrv.prism.parser).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from importlib import resources
from typing import Any

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError
from lark.tree import Meta

from radrv.errors import Pos, RadrvError
from radrv.prism import ast, nodes
from radrv.prism.tables import load_parser

_OPENERS = {"LPAR", "LSQB", "LBRACE"}
_CLOSERS = {"RPAR", "RSQB", "RBRACE"}


class DropNewlines:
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
def grammar() -> str:
    return resources.files("radrv.prism").joinpath("prism.lark").read_text(encoding="utf-8")


@functools.cache
def lark_parser(start: str) -> Lark:
    postlex = DropNewlines() if start == "model" else _PropertyNewlines()
    return load_parser(grammar(), start, postlex, propagate_positions=True, maybe_placeholders=False)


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
        pattern = lark_parser(start).get_terminal(name).pattern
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
        return ast.Literal(self._pos(meta), nodes.number(str(ch[0])))

    def true(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Literal(self._pos(meta), True)

    def false(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Literal(self._pos(meta), False)

    def ident(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Ident(self._pos(meta), str(ch[0]))

    def label_ref(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.LabelRef(self._pos(meta), nodes.unquote(ch[0]))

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
        return nodes.chain(self._pos(meta), ch[0], [("|", e) for e in ch[1:]])

    def conj(self, meta: Meta, ch: list[Any]) -> Any:
        return nodes.chain(self._pos(meta), ch[0], [("&", e) for e in ch[1:]])

    def sum(self, meta: Meta, ch: list[Any]) -> Any:
        rest = [(str(op.children[0]), e) for op, e in zip(ch[1::2], ch[2::2], strict=True)]
        return nodes.chain(self._pos(meta), ch[0], rest)

    product = sum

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
            if tok.type != "ESCAPED_STRING" and not str(tok).isdigit():
                raise RadrvError(f"reward structure index {tok}: give a number 1, 2, ... or a quoted name",
                                 self._tpos(tok))
            reward = nodes.unquote(tok) if tok.type == "ESCAPED_STRING" else int(str(tok))
            rest = rest[1:]
        if rest and isinstance(rest[0], Tree) and rest[0].data == "minmax":
            kind = "R" + str(rest[0].children[0])
            rest = rest[1:]
        bound, path = rest
        return ast.RewardQuery(self._pos(meta), kind, reward, path, bound)

    def steady_query(self, meta: Meta, ch: list[Any]) -> Any:
        return ast.Unsupported(self._pos(meta), "S (steady-state) query")

    def time_bound(self, meta: Meta, ch: list[Any]) -> Any:
        return nodes.step_bound(str(ch[0].children[0]), ch[1])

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
        return ("type", str(ch[0]), self._pos(meta))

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
        return ast.Label(nodes.unquote(ch[0]), ch[1], self._tpos(ch[0]))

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
        return nodes.certain_update(ch[0], self._pos(meta))

    def updates(self, meta: Meta, ch: list[Any]) -> Any:
        return tuple(ch)

    def no_update(self, meta: Meta, ch: list[Any]) -> Any:
        return (nodes.certain_update((), self._pos(meta)),)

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
            name, ch = nodes.unquote(ch[0]), ch[1:]
        return ast.RewardStruct(name, tuple(ch), self._pos(meta))

    def model(self, meta: Meta, ch: list[Any]) -> Any:
        return list(ch)

    # -- property files
    def property(self, meta: Meta, ch: list[Any]) -> Any:
        if len(ch) == 2:
            return ("property", nodes.unquote(ch[0]), ch[1], self._pos(meta))
        return ("property", None, ch[0], self._pos(meta))

    def properties(self, meta: Meta, ch: list[Any]) -> Any:
        return list(ch)


def _spans(tree: Tree) -> Iterator[tuple[int, int, int, int]]:
    """Where each property's expression is written (its own tokens, outer parentheses excluded)."""
    for sub in tree.children:
        if isinstance(sub, Tree) and sub.data == "property":
            meta = sub.children[-1].meta
            yield meta.line, meta.column, meta.end_line, meta.end_column


def parse(text: str, start: str, file: str | None) -> list[Any]:
    """The items of a model (``start="model"``) or property file (``"properties"``), as
    radrv.prism.parser assembles them; a syntax error is raised as a RadrvError."""
    try:
        tree = lark_parser(start).parse(text)
    except UnexpectedInput as err:
        raise _syntax_error(err, file, start) from None
    try:
        items = _ToAst(file).transform(tree)
    except VisitError as err:  # a rule the transformer refuses, with its place
        if isinstance(err.orig_exc, RadrvError):
            raise err.orig_exc from None
        raise
    if start == "model":
        return items
    spans = _spans(tree)
    return [(*item, next(spans)) if isinstance(item, tuple) else item for item in items]
