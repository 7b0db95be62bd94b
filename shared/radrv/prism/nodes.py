"""The AST pieces both parsers build alike (the fast one and lark's), so their trees cannot drift."""

from __future__ import annotations

from fractions import Fraction

from radrv.errors import Pos
from radrv.prism import ast

BALANCED_AT = 32  # operators in one chain from which it is built as a balanced tree


def number(text: str) -> int | Fraction:
    """PRISM literals: digits only is an int, anything with '.' or an exponent a double (exact)."""
    if any(c in text for c in ".eE"):
        return Fraction(text)
    return int(text)


def unquote(text: str) -> str:
    """A string token's contents (escapes are kept as written)."""
    return text[1:-1]


def chain(pos: Pos, first: ast.Expr, rest: list[tuple[str, ast.Expr]]) -> ast.Expr:
    """``first op1 e1 op2 e2 ...`` of one flat rule (| & + - * /): left-associative as PRISM reads
    it; a chain of ``BALANCED_AT`` or more is built as a balanced tree of the same value (``a - b``
    as ``a + -b``, ``a / b`` as ``a * (1/b)``: exact arithmetic does not care how a sum is grouped),
    so that no later walk over it recurses deeper than its logarithm."""
    if len(rest) < BALANCED_AT:
        out = first
        for op, right in rest:
            out = ast.Binary(pos, op, out, right)
        return out
    one = ast.Literal(pos, 1)
    terms = [first] + [ast.Unary(e.pos, "-", e) if op == "-" else ast.Binary(e.pos, "/", one, e) if op == "/"
                       else e for op, e in rest]
    ops = {op for op, _ in rest}  # one rule's: {+, -}, {*, /}, {&} or {|}
    join = "+" if ops & {"+", "-"} else "*" if ops & {"*", "/"} else ops.pop()
    while len(terms) > 1:
        terms = [ast.Binary(pos, join, *terms[i:i + 2]) if i + 1 < len(terms) else terms[i]
                 for i in range(0, len(terms), 2)]
    return terms[0]


def step_bound(op: str, value: ast.Expr) -> ast.Expr:
    """The bound of ``F<=k`` / ``F<k`` as the largest step count: discrete time makes ``<k`` ``<=k-1``."""
    if op == "<":
        return ast.Binary(value.pos, "-", value, ast.Literal(value.pos, 1))
    return value


def certain_update(assignments: tuple[ast.Assignment, ...], pos: Pos) -> ast.Update:
    """An update written without a probability (``(s'=1)``, or ``true`` for none): probability 1."""
    return ast.Update(ast.Literal(pos, 1), assignments, pos)
