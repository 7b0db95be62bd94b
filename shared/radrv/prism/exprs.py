"""Generic traversals of expression trees: rewriting (renaming, substitution) and walking."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import msgspec

from radrv.prism import ast


def _children_fields(node: ast.Expr) -> Iterator[tuple[str, object]]:
    for name in node.__struct_fields__:
        if name != "pos":
            yield name, getattr(node, name)


def _rebuild(value: object, fn: Callable[[ast.Expr], ast.Expr]) -> object:
    if isinstance(value, ast.Expr):
        return map_expr(value, fn)
    if isinstance(value, ast.Bound):
        return ast.Bound(value.op, map_expr(value.value, fn))
    if isinstance(value, tuple):
        return tuple(_rebuild(v, fn) for v in value)
    return value


def map_expr(expr: ast.Expr, fn: Callable[[ast.Expr], ast.Expr]) -> ast.Expr:
    """Rebuild ``expr`` bottom-up, applying ``fn`` to every node after its children."""
    changes = {name: _rebuild(v, fn) for name, v in _children_fields(expr)}
    return fn(msgspec.structs.replace(expr, **changes))


def walk(expr: ast.Expr) -> Iterator[ast.Expr]:
    """Every node of ``expr``, parents before children."""
    yield expr
    for _, value in _children_fields(expr):
        if isinstance(value, ast.Expr):
            yield from walk(value)
        elif isinstance(value, ast.Bound):
            yield from walk(value.value)
        elif isinstance(value, tuple):
            for v in value:
                if isinstance(v, ast.Expr):
                    yield from walk(v)


def rename(expr: ast.Expr, mapping: dict[str, str]) -> ast.Expr:
    """Rename identifiers (module renaming ``module B = A [x=y]``)."""

    def one(node: ast.Expr) -> ast.Expr:
        if isinstance(node, ast.Ident) and node.name in mapping:
            return ast.Ident(node.pos, mapping[node.name])
        return node

    return map_expr(expr, one)
