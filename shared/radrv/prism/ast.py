"""The PRISM AST: expressions, models and properties, each node carrying its source position.

Shared by the parser (which builds it), the state-space builder, the numeric checker and the
parametric engine (which read it). Property queries (``P=? [...]``, ``R{"r"}=? [...]``) are
expression nodes too, so arithmetic over them (``C_S2 * P=? [F s=2]``) is an ordinary expression.
"""

from __future__ import annotations

from fractions import Fraction

import msgspec

from radrv.errors import Pos


class Expr(msgspec.Struct, frozen=True):
    """Base of every expression node."""

    pos: Pos


class Literal(Expr):
    value: bool | int | Fraction  # doubles are exact decimals: 0.4 is Fraction(2, 5)


class Ident(Expr):
    name: str


class LabelRef(Expr):
    """``"label"`` inside a property (``"init"`` and ``"deadlock"`` are built in)."""

    name: str


class Unary(Expr):
    op: str  # "!" or "-"
    operand: Expr


class Binary(Expr):
    op: str  # + - * / = != < <= > >= & | => <=>
    left: Expr
    right: Expr


class Ite(Expr):
    cond: Expr
    then: Expr
    other: Expr


class Call(Expr):
    func: str  # min max floor ceil pow mod log
    args: tuple[Expr, ...]


# --- property queries -------------------------------------------------------------------------


class Bound(msgspec.Struct, frozen=True):
    op: str  # "<" "<=" ">" ">="
    value: Expr


class Until(Expr):
    """``left U<=k right``; ``F φ`` is ``true U φ`` (left is None); ``bound`` None means unbounded."""

    left: Expr | None
    right: Expr
    bound: Expr | None = None


class Globally(Expr):
    operand: Expr
    bound: Expr | None = None


class Next(Expr):
    """Parsed so it can be refused with a clear message."""

    operand: Expr


class ReachReward(Expr):
    """``F φ`` inside ``R[...]``: reward accumulated until φ is reached."""

    target: Expr


class Cumulative(Expr):
    bound: Expr


class Unsupported(Expr):
    """An operator the checker refuses (``S``, ``I=k``, ...), kept so the error names it."""

    what: str


class ProbQuery(Expr):
    kind: str  # "P", "Pmin", "Pmax" (all equal on a DTMC)
    path: Until | Globally | Next | Unsupported
    bound: Bound | None = None  # None means "=?"


class RewardQuery(Expr):
    kind: str  # "R", "Rmin", "Rmax"
    reward: str | int | None  # name, 1-based index, or None for the first structure
    path: ReachReward | Cumulative | Unsupported
    bound: Bound | None = None


class Property(msgspec.Struct, frozen=True):
    name: str | None
    text: str  # the property as written, whitespace normalised
    expr: Expr
    pos: Pos


# --- models -----------------------------------------------------------------------------------


class Constant(msgspec.Struct, frozen=True):
    name: str
    type: str  # "int" "double" "bool"
    value: Expr | None
    pos: Pos


class Formula(msgspec.Struct, frozen=True):
    name: str
    expr: Expr
    pos: Pos


class Label(msgspec.Struct, frozen=True):
    name: str
    expr: Expr
    pos: Pos


class Variable(msgspec.Struct, frozen=True):
    name: str
    type: str  # "int" or "bool"
    low: Expr | None  # bounds for int
    high: Expr | None
    init: Expr | None
    pos: Pos


class Assignment(msgspec.Struct, frozen=True):
    var: str
    expr: Expr
    pos: Pos


class Update(msgspec.Struct, frozen=True):
    prob: Expr  # Literal(1) when omitted
    assignments: tuple[Assignment, ...]  # empty for "true"
    pos: Pos


class Command(msgspec.Struct, frozen=True):
    action: str | None
    guard: Expr
    updates: tuple[Update, ...]
    pos: Pos


class Module(msgspec.Struct, frozen=True):
    name: str
    variables: tuple[Variable, ...]
    commands: tuple[Command, ...]
    pos: Pos


class RewardItem(msgspec.Struct, frozen=True):
    action: str | None  # None: a state reward; "" for [] transition rewards
    guard: Expr
    value: Expr
    pos: Pos


class RewardStruct(msgspec.Struct, frozen=True):
    name: str | None
    items: tuple[RewardItem, ...]
    pos: Pos


class Model(msgspec.Struct, frozen=True):
    type: str  # "dtmc"
    constants: tuple[Constant, ...] = ()
    formulas: tuple[Formula, ...] = ()
    labels: tuple[Label, ...] = ()
    globals: tuple[Variable, ...] = ()
    modules: tuple[Module, ...] = ()
    rewards: tuple[RewardStruct, ...] = ()
    init: Expr | None = None
    file: str | None = None
    source: str = ""
