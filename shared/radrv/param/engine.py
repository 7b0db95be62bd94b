"""Closed-form values of PCTL properties on a parametric DTMC, as rational functions.

Each query is reduced with the value-agnostic graph precomputations (Prob0/Prob1 on the support
graph, targets made absorbing, states the initial state cannot reach dropped) and then solved by
lumping bisimilar states and state elimination (unbounded) or exact unrolling (step-bounded).
Arithmetic around queries (``C_S2 * P=? [F s=2]``) is ordinary rational-function arithmetic, and
a top-level comparison (``... <= MAX_C2``) becomes the property's bound. In program form
(``form="program"``) the elimination is recorded as a straight-line program instead of expanded
(``radrv.param.program``): for chains whose closed form is too large to write down.

The graph analysis is valid for every parameter point where each transition of the support has
a positive probability (the interior of a well-defined region), which is also Storm's premise.
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction
from typing import TYPE_CHECKING

import msgspec

from radrv.check import graph
from radrv.errors import RadrvError
from radrv.param.eliminate import DEFAULT_ORDER, eliminate
from radrv.param.lump import lump
from radrv.param.program import FORMS, Builder, Node
from radrv.param.ratfunc import RatFunc, Ring
from radrv.param.unroll import unroll
from radrv.prism import ast
from radrv.prism.exprs import walk

if TYPE_CHECKING:
    from radrv.dtmc import ExplicitDTMC

COMPARISONS = {"<", "<=", ">", ">="}
FLIPPED = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}


class Infinite:
    """The value of an expected reward whose target is missed with positive probability."""

    def __repr__(self) -> str:
        return "inf"


INF = Infinite()
Value = RatFunc | Node | Infinite


class Result(msgspec.Struct, frozen=True):
    """One property's closed form: ``value`` (``INF`` when infinite), its kind and bound."""

    value: Value
    kind: str  # "reachability" | "reward" | "bounded"
    bound: tuple[str, Fraction] | None


class Engine:
    """Answers the queries of one parametric DTMC (values already over ``ring``)."""

    def __init__(self, dtmc: ExplicitDTMC, ring: Ring, order: str = DEFAULT_ORDER,
                 form: str = "closed") -> None:
        if form not in FORMS:
            raise ValueError(f"unknown form {form!r} (choose from {', '.join(FORMS)})")
        if len(dtmc.initial) != 1:
            found = len(dtmc.initial)
            raise RadrvError(f"the parametric engine needs exactly one initial state, found {found}")
        self.dtmc = dtmc
        self.ring = ring
        self.order = order
        self.initial = dtmc.initial[0]
        self.rows = [{t: ring.coerce(v) for t, v in row.items() if v != 0} for row in dtmc.rows]
        self.preds = graph.predecessors(self.rows)
        self.kinds: set[str] = set()
        # program form: what the eliminations record (None: they expand rational functions)
        self.program = Builder(len(ring.names)) if form == "program" else None

    # --- properties ---------------------------------------------------------------------------

    def result(self, prop: ast.Property) -> Result:
        """The closed form of a whole property: a query, arithmetic over queries, or a comparison."""
        self.kinds = set()
        expr, bound = prop.expr, None
        if not _has_query(expr) and not any(isinstance(n, ast.Unsupported) for n in walk(expr)):
            raise RadrvError("a property must contain a P or R query", expr.pos)  # not a state formula
        if isinstance(expr, (ast.ProbQuery, ast.RewardQuery)) and expr.bound is not None:
            bound = (expr.bound.op, self._constant(expr.bound.value))
        elif isinstance(expr, ast.Binary) and expr.op in COMPARISONS:
            if _has_query(expr.left) and not _has_query(expr.right):
                bound, expr = (expr.op, self._constant(expr.right)), expr.left
            elif _has_query(expr.right) and not _has_query(expr.left):
                bound, expr = (FLIPPED[expr.op], self._constant(expr.left)), expr.right
        value = self.value(expr)
        if not self.kinds:
            raise RadrvError("a property must contain a P or R query", expr.pos)
        kind = next(k for k in ("bounded", "reward", "reachability") if k in self.kinds)
        return Result(value, kind, bound)

    def value(self, expr: ast.Expr) -> Value:
        """The numeric expression ``expr`` (queries, constants, + - * /) as a rational function."""
        if isinstance(expr, ast.ProbQuery):
            return self.probability(expr.path)
        if isinstance(expr, ast.RewardQuery):
            return self.reward(expr)
        if isinstance(expr, ast.Literal) and not isinstance(expr.value, bool):
            return self.ring.const(expr.value)
        if isinstance(expr, ast.Unary) and expr.op == "-":
            inner = self.value(expr.operand)
            if isinstance(inner, Infinite):
                raise _not_plus_infinity(expr)
            return -inner
        if isinstance(expr, ast.Binary) and expr.op in "+-*/":
            return _arith(expr, self.value(expr.left), self.value(expr.right))
        if isinstance(expr, ast.Unsupported):
            raise RadrvError(f"the parametric engine does not support {expr.what}", expr.pos)
        if not _has_query(expr):
            return self.ring.coerce(self._constant(expr))
        raise RadrvError("only + - * / may combine queries in a parametric property", expr.pos)

    def _constant(self, expr: ast.Expr) -> Fraction:
        value = self.dtmc.value_of(expr)
        if isinstance(value, RatFunc):
            if value.is_constant():
                return value.constant_value()
            raise RadrvError("a bound or step count may not depend on a parameter", expr.pos)
        if isinstance(value, bool) or not isinstance(value, (int, Fraction, float)):
            raise RadrvError("expected a number here", expr.pos)
        return Fraction(value)

    def _steps(self, expr: ast.Expr) -> int:
        k = self._constant(expr)
        if k.denominator != 1 or k < 0:
            raise RadrvError(f"a step bound must be a non-negative integer, not {k}", expr.pos)
        return int(k)

    def _states(self, expr: ast.Expr | None) -> frozenset[int] | None:
        return None if expr is None else self._sat(expr)

    def _sat(self, expr: ast.Expr) -> frozenset[int]:
        """The states satisfying a path operand (a query nested in it has no closed form here)."""
        for node in walk(expr):
            if isinstance(node, (ast.ProbQuery, ast.RewardQuery)):
                raise RadrvError("the parametric engine does not support a P or R query inside a path "
                                 "formula", node.pos)
        return self.dtmc.sat(expr)

    # --- probabilities ------------------------------------------------------------------------

    def probability(self, path: ast.Expr) -> RatFunc:
        if isinstance(path, ast.Until):
            left, right = self._states(path.left), self._states(path.right)
            assert right is not None
            if path.bound is None:
                self.kinds.add("reachability")
                return self.until(left, right)
            self.kinds.add("bounded")
            return self.bounded_until(left, right, self._steps(path.bound))
        if isinstance(path, ast.Globally):
            bad = frozenset(range(len(self.rows))) - self._sat(path.operand)
            if path.bound is None:
                self.kinds.add("reachability")
                return 1 - self.until(None, bad)
            self.kinds.add("bounded")
            return 1 - self.bounded_until(None, bad, self._steps(path.bound))
        if isinstance(path, ast.Next):
            self.kinds.add("bounded")
            targets = self._sat(path.operand)
            return sum((p for t, p in self.rows[self.initial].items() if t in targets), self.ring.zero)
        what = path.what if isinstance(path, ast.Unsupported) else type(path).__name__
        raise RadrvError(f"the parametric engine does not support {what} in P[...]", path.pos)

    def until(self, left: frozenset[int] | None, right: frozenset[int]) -> RatFunc:
        """P(left U right) from the initial state, by reduction and state elimination."""
        no, yes = graph.prob01(self.rows, left, right)
        if self.initial in yes:
            return self.ring.one
        if self.initial in no:
            return self.ring.zero
        maybe = self._reachable_within(lambda s: s not in no and s not in yes)
        b = {s: sum((p for t, p in self.rows[s].items() if t in yes), self.ring.zero) for s in maybe}
        return self._solve(maybe, b)

    def bounded_until(self, left: frozenset[int] | None, right: frozenset[int], k: int) -> RatFunc:
        no = graph.prob0(self.rows, left, right, self.preds)
        fixed = dict.fromkeys(right, self.ring.one) | dict.fromkeys(no, self.ring.zero)
        return unroll(self.rows, self.initial, k, fixed, {}, self.ring.zero)

    def _solve(self, transient: frozenset[int], b: dict[int, RatFunc]) -> RatFunc | Node:
        """``x[initial]`` of ``x = b + P x`` on ``transient``: lumped (exactly, on the rational
        functions), then eliminated: expanding them, or recording a program."""
        zero, one = self.ring.zero, self.ring.one
        quotient = lump(self.rows, transient, b, self.initial, zero)
        blocks = range(len(quotient.rows))
        rows, rhs = quotient.rows, quotient.b
        if self.program is not None:
            of = self.program.of
            rows = [{t: of(v) for t, v in row.items()} for row in rows]
            rhs = {k: of(v) for k, v in rhs.items()}
            zero, one = of(0), of(1)
        return eliminate(rows, blocks, rhs, quotient.initial, zero, one, self.order)

    def _reachable_within(self, keep: Callable[[int], bool]) -> frozenset[int]:
        """States kept by ``keep`` that the initial state reaches through kept states only."""
        seen = {self.initial}
        stack = [self.initial]
        while stack:
            s = stack.pop()
            for t in self.rows[s]:
                if t not in seen and keep(t):
                    seen.add(t)
                    stack.append(t)
        return frozenset(seen)

    # --- rewards ------------------------------------------------------------------------------

    def reward(self, query: ast.RewardQuery) -> Value:
        gain = self._reward_vector(query)
        path = query.path
        if isinstance(path, ast.ReachReward):
            self.kinds.add("reward")
            targets = self._sat(path.target)
            if self.initial in targets:
                return self.ring.zero
            _, yes = graph.prob01(self.rows, None, targets)
            if self.initial not in yes:
                return INF
            maybe = self._reachable_within(lambda s: s not in targets)
            return self._solve(maybe, {s: gain[s] for s in maybe})
        if isinstance(path, ast.Cumulative):
            self.kinds.add("bounded")
            k = self._steps(path.bound)
            return unroll(self.rows, self.initial, k, {}, dict(enumerate(gain)), self.ring.zero)
        what = path.what if isinstance(path, ast.Unsupported) else type(path).__name__
        raise RadrvError(f"the parametric engine does not support {what} in R[...]", path.pos)

    def _reward_vector(self, query: ast.RewardQuery) -> list[RatFunc]:
        """Per state: state reward plus the expected transition reward of its one step."""
        name = self.dtmc.reward_name(query.reward, query.pos)
        n = len(self.rows)
        zero = [0] * n
        state = self.dtmc.state_rewards.get(name, zero)
        trans = self.dtmc.transition_rewards.get(name, zero)
        return [self.ring.coerce(state[s]) + self.ring.coerce(trans[s]) for s in range(n)]


def _has_query(expr: ast.Expr) -> bool:
    return any(isinstance(n, (ast.ProbQuery, ast.RewardQuery)) for n in walk(expr))


def _arith(expr: ast.Binary, left: Value, right: Value) -> Value:
    if isinstance(left, Infinite) or isinstance(right, Infinite):
        return _infinite_arith(expr, left, right)
    if expr.op == "+":
        return left + right
    if expr.op == "-":
        return left - right
    if expr.op == "*":
        return left * right
    if right.is_zero():
        raise RadrvError("division by zero", expr.pos)
    return left / right


def _infinite_arith(expr: ast.Binary, left: Value, right: Value) -> Infinite:
    """An infinite operand gives +inf at every point only in inf + x, inf - x (x finite) and
    inf * c, inf / c (c a positive constant); anything else (-inf, inf - inf, 0 * inf, a sign
    that depends on the point) has no closed form here and is refused, not guessed."""

    def positive(v: Value) -> bool:
        return isinstance(v, Infinite) or (v.is_constant() and v.constant_value() > 0)

    if expr.op == "/" and isinstance(right, Infinite):
        raise RadrvError("division by an infinite expected reward", expr.pos)
    if expr.op == "+" or (expr.op == "-" and not isinstance(right, Infinite)):
        return INF
    if expr.op in "*/" and positive(left) and positive(right):
        return INF
    raise _not_plus_infinity(expr)


def _not_plus_infinity(expr: ast.Expr) -> RadrvError:
    return RadrvError("an infinite expected reward here does not give +inf at every parameter point "
                      "(-inf, inf - inf, 0 * inf): the parametric engine cannot represent it", expr.pos)
