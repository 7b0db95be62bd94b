"""PCTL and reward properties of an explicit DTMC, in the initial state, exactly or in floating point.

The method is the textbook one PRISM and Storm use (Baier & Katoen 2008, §10.2): a state formula
becomes a set of states; ``P[φ1 U φ2]`` first fixes the states of probability 0 and 1 by graph
search, then solves one linear system over the remaining ("maybe") states; bounded operators are
k rounds of matrix-vector products; ``G φ`` is ``1 - P[F ¬φ]``; ``R[F φ]`` is infinite wherever φ
is not reached almost surely and otherwise the solution of ``x = r + A x``. A state's reward is its
state reward plus the expected reward of its outgoing transition. ``Pmin``/``Pmax`` equal ``P`` on
a DTMC.

A model with several initial states: a property's value is reported in the first one (the lowest
state index, which the builder's breadth-first order makes the first initial valuation), and a
true/false property holds when it holds in every initial state (PRISM's default for booleans).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from radrv.check.graph import predecessors, prob0, prob1
from radrv.check.linear import Arithmetic, Exact, Progress
from radrv.dtmc import ExplicitDTMC
from radrv.errors import Pos, RadrvError
from radrv.prism import ast
from radrv.prism.compile import modulo, round_half_up

Number = Fraction | float | int
INF = math.inf

COMPARE: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "=": operator.eq,
    "!=": operator.ne,
}
ARITHMETIC: dict[str, Callable[[Any, Any], Any]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
}
LOGIC: dict[str, Callable[[bool, bool], bool]] = {
    "&": lambda a, b: a and b,
    "|": lambda a, b: a or b,
    "=>": lambda a, b: (not a) or b,
    "<=>": operator.eq,
}
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "min": min,
    "max": max,
    "floor": math.floor,
    "ceil": math.ceil,
    "round": round_half_up,
    "pow": pow,
    "mod": modulo,
    "log": math.log,
}  # over query values (exact or float), with the builder's meaning of round and mod


@dataclass(frozen=True)
class Outcome:
    """One property's result in the initial state."""

    property: ast.Property
    value: Number | None  # the numeric value (math.inf for an infinite reward); None if purely boolean
    satisfied: bool | None  # for bounded queries and comparisons; None for "=?" queries


def _children(expr: ast.Expr) -> list[ast.Expr]:
    found: list[ast.Expr] = []
    for name in expr.__struct_fields__:
        value = getattr(expr, name)
        if isinstance(value, ast.Expr):
            found.append(value)
        elif isinstance(value, tuple):
            found.extend(v for v in value if isinstance(v, ast.Expr))
    return found


def _needs_checker(expr: ast.Expr) -> bool:
    """Whether ``expr`` holds a query (or an operator to refuse), so the builder cannot evaluate it."""
    if isinstance(expr, (ast.ProbQuery, ast.RewardQuery, ast.Unsupported, ast.Until, ast.Globally, ast.Next)):
        return True
    return any(_needs_checker(child) for child in _children(expr))


def _is_state_formula(expr: ast.Expr) -> bool:
    """Whether a query-free expression is boolean by its form (labels, comparisons, logic)."""
    if isinstance(expr, ast.LabelRef):
        return True
    if isinstance(expr, ast.Literal):
        return isinstance(expr.value, bool)
    if isinstance(expr, ast.Unary):
        return expr.op == "!"
    if isinstance(expr, ast.Binary):
        return expr.op in LOGIC or expr.op in COMPARE
    if isinstance(expr, ast.Ite):
        return _is_state_formula(expr.then)
    return False


def _unsupported(what: str, pos: Pos) -> RadrvError:
    return RadrvError(f"{what} is not supported by radrv check", pos)


class Checker:
    """Checks properties of one DTMC; caches every subformula's states and values between properties."""

    def __init__(
        self, dtmc: ExplicitDTMC[Any], arithmetic: Arithmetic | None = None, progress: Progress | None = None
    ) -> None:
        if not dtmc.initial:
            raise RadrvError("the model has no initial state")
        self.dtmc = dtmc
        self.ar = arithmetic or Exact()
        self.progress = progress
        self.rows = [{t: self.ar.convert(p) for t, p in row.items()} for row in dtmc.rows]
        self.preds = predecessors(dtmc.rows)
        self.everything = frozenset(range(dtmc.num_states))
        self._sets: dict[ast.Expr, frozenset[int]] = {}
        self._vectors: dict[ast.Expr, list[Any]] = {}
        self._constants: dict[ast.Expr, Any] = {}

    # --- properties ---------------------------------------------------------------------------

    def check(self, prop: ast.Property) -> Outcome:
        expr, initial = prop.expr, self.dtmc.initial
        if isinstance(expr, (ast.ProbQuery, ast.RewardQuery)) and expr.bound is not None:
            value = self._query_value(expr, initial[0])
            satisfied = all(self._evaluate(expr, s, boolean=True) for s in initial)
            return Outcome(prop, value, satisfied)
        if isinstance(expr, ast.Binary) and expr.op in COMPARE and _needs_checker(expr):
            side = expr.left if _needs_checker(expr.left) else expr.right
            value = self._evaluate(side, initial[0])
            satisfied = all(self._evaluate(expr, s) for s in initial)
            return Outcome(prop, value, satisfied)
        boolean = not _needs_checker(expr) and _is_state_formula(expr)  # "label", s=0 as a property
        results = [self._evaluate(expr, s, boolean) for s in initial]
        if all(isinstance(r, bool) for r in results):
            return Outcome(prop, None, all(results))
        return Outcome(prop, results[0], None)

    def validate(self, prop: ast.Property) -> None:
        """Raise now the error checking ``prop`` would raise for an unsupported operator, an undefined
        constant in a bound, or an unknown reward structure, so a run fails before any output."""
        stack = [prop.expr]
        while stack:
            node = stack.pop()
            if isinstance(node, (ast.Unsupported, ast.Next)):
                raise self._refusal(node)
            if isinstance(node, (ast.ProbQuery, ast.RewardQuery)) and node.bound is not None:
                self._constant(node.bound.value)
            if isinstance(node, (ast.Until, ast.Globally, ast.Cumulative)) and node.bound is not None:
                self._steps(node.bound)
            if isinstance(node, ast.RewardQuery):
                self.dtmc.reward_name(node.reward, node.pos)
            stack.extend(_children(node))

    def values(self, query: ast.ProbQuery | ast.RewardQuery) -> list[Number]:
        """The query's value in every state (math.inf where a reward is infinite)."""
        return [self._number(v) for v in self._vector(query)]

    # --- expressions --------------------------------------------------------------------------

    def _evaluate(self, expr: ast.Expr, s: int, boolean: bool = False) -> Any:
        """``expr`` in state ``s``; ``boolean`` says a query-free part is a state formula."""
        if isinstance(expr, (ast.ProbQuery, ast.RewardQuery)):
            value = self._query_value(expr, s)
            if expr.bound is None:
                return value
            return COMPARE[expr.bound.op](value, self._constant(expr.bound.value))
        if not _needs_checker(expr):
            return s in self.states(expr) if boolean else self._constant(expr)
        try:
            value = self._evaluate_compound(expr, s, boolean)
        except ZeroDivisionError:
            raise RadrvError("division by zero", expr.pos) from None
        except (ArithmeticError, ValueError, TypeError) as err:
            raise RadrvError(f"cannot evaluate: {err}", expr.pos) from None
        if isinstance(value, float) and math.isnan(value):
            raise RadrvError("the value is undefined (such as inf - inf)", expr.pos)
        return value

    def _evaluate_compound(self, expr: ast.Expr, s: int, boolean: bool) -> Any:
        if isinstance(expr, ast.Unary):
            if expr.op == "!":
                return not self._evaluate(expr.operand, s, boolean=True)
            return -self._evaluate(expr.operand, s)
        if isinstance(expr, ast.Binary):
            if expr.op in LOGIC:
                left = self._evaluate(expr.left, s, boolean=True)
                return LOGIC[expr.op](left, self._evaluate(expr.right, s, boolean=True))
            op = COMPARE.get(expr.op) or ARITHMETIC[expr.op]
            return op(self._evaluate(expr.left, s), self._evaluate(expr.right, s))
        if isinstance(expr, ast.Ite):
            branch = expr.then if self._evaluate(expr.cond, s, boolean=True) else expr.other
            return self._evaluate(branch, s, boolean)
        if isinstance(expr, ast.Call):
            return FUNCTIONS[expr.func](*(self._evaluate(a, s) for a in expr.args))
        raise self._refusal(expr)

    def _refusal(self, expr: ast.Expr) -> RadrvError:
        if isinstance(expr, ast.Unsupported):
            return _unsupported(expr.what, expr.pos)
        if isinstance(expr, ast.Next):
            return _unsupported("the next operator X", expr.pos)
        return RadrvError("a path formula is only allowed inside P[...] or R[...]", expr.pos)

    def _constant(self, expr: ast.Expr) -> Any:
        if expr not in self._constants:
            self._constants[expr] = self.dtmc.value_of(expr)
        return self._constants[expr]

    def states(self, expr: ast.Expr) -> frozenset[int]:
        """The states satisfying the state formula ``expr``."""
        found = self._sets.get(expr)
        if found is None:
            found = self._states(expr)
            self._sets[expr] = found
        return found

    def _states(self, expr: ast.Expr) -> frozenset[int]:
        if not _needs_checker(expr):
            return frozenset(self.dtmc.sat(expr))
        if isinstance(expr, ast.Unary) and expr.op == "!":
            return self.everything - self.states(expr.operand)
        if isinstance(expr, ast.Binary) and expr.op in LOGIC:
            left, right = self.states(expr.left), self.states(expr.right)
            if expr.op == "&":
                return left & right
            if expr.op == "|":
                return left | right
            if expr.op == "=>":
                return (self.everything - left) | right
            return self.everything - (left ^ right)
        return frozenset(s for s in self.everything if self._evaluate(expr, s, boolean=True))

    # --- queries ------------------------------------------------------------------------------

    def _number(self, value: Any) -> Number:
        return INF if isinstance(value, float) and value == INF else self.ar.output(value)

    def _query_value(self, query: ast.ProbQuery | ast.RewardQuery, s: int) -> Number:
        return self._number(self._vector(query)[s])

    def _vector(self, query: ast.ProbQuery | ast.RewardQuery) -> list[Any]:
        found = self._vectors.get(query)
        if found is None:
            found = (
                self._probabilities(query.path) if isinstance(query, ast.ProbQuery) else self._rewards(query)
            )
            self._vectors[query] = found
        return found

    def _probabilities(self, path: ast.Expr) -> list[Any]:
        if isinstance(path, ast.Until):
            left = None if path.left is None else self.states(path.left)
            return self._until(left, self.states(path.right), path.bound)
        if isinstance(path, ast.Globally):
            bad = self.everything - self.states(path.operand)
            return [self.ar.one - v for v in self._until(None, bad, path.bound)]
        raise self._refusal(path)

    def _until(self, left: frozenset[int] | None, right: frozenset[int], bound: ast.Expr | None) -> list[Any]:
        no = prob0(self.dtmc.rows, left, right, self.preds)
        yes = right if bound is not None else prob1(self.dtmc.rows, left, right, self.preds, no)
        maybe = [s for s in range(self.dtmc.num_states) if s not in no and s not in yes]
        zero, one = self.ar.zero, self.ar.one
        b = [sum((p for t, p in self.rows[s].items() if t in yes), start=zero) for s in maybe]
        solution = self._solve(maybe, b, bound)
        values = [one if s in yes else zero for s in range(self.dtmc.num_states)]
        for s, v in zip(maybe, solution, strict=True):
            values[s] = v
        return values

    def _rewards(self, query: ast.RewardQuery) -> list[Any]:
        reward = self._reward_vector(query)
        path = query.path
        if isinstance(path, ast.Cumulative):
            return self._solve(list(range(self.dtmc.num_states)), reward, path.bound)
        if not isinstance(path, ast.ReachReward):
            raise self._refusal(path)
        target = self.states(path.target)
        finite = prob1(self.dtmc.rows, None, target, self.preds)
        unknown = [s for s in range(self.dtmc.num_states) if s in finite and s not in target]
        solution = self._solve(unknown, [reward[s] for s in unknown], None)
        values: list[Any] = [self.ar.zero if s in target else INF for s in range(self.dtmc.num_states)]
        for s, v in zip(unknown, solution, strict=True):
            values[s] = v
        return values

    def _reward_vector(self, query: ast.RewardQuery) -> list[Any]:
        """Per-state reward: the state reward plus the expected reward of the next transition."""
        name = self.dtmc.reward_name(query.reward, query.pos)
        parts = [p[name] for p in (self.dtmc.state_rewards, self.dtmc.transition_rewards) if name in p]
        zero = self.ar.zero
        return [sum((self.ar.convert(p[s]) for p in parts), start=zero) for s in range(self.dtmc.num_states)]

    def _solve(self, unknowns: list[int], b: Sequence[Any], bound: ast.Expr | None) -> list[Any]:
        """``x = A x + b`` on ``unknowns``: solved exactly, or iterated ``bound`` times from 0."""
        where = {s: i for i, s in enumerate(unknowns)}
        rows = [{where[t]: p for t, p in self.rows[s].items() if t in where} for s in unknowns]
        if bound is None:
            return self.ar.solve(rows, b, self.progress)
        return self.ar.iterate(rows, b, self._steps(bound), self.progress)

    def _steps(self, bound: ast.Expr) -> int:
        steps = self._constant(bound)
        if (
            isinstance(steps, bool)
            or not isinstance(steps, (int, Fraction))
            or steps != int(steps)
            or steps < 0
        ):
            raise RadrvError(f"a step bound must be a non-negative integer, not {steps}", bound.pos)
        return int(steps)


def check_all(
    dtmc: ExplicitDTMC[Any],
    properties: Sequence[ast.Property],
    arithmetic: Arithmetic | None = None,
    progress: Progress | None = None,
) -> list[Outcome]:
    """Every property in order, sharing one checker (and so its caches)."""
    checker = Checker(dtmc, arithmetic, progress)
    return [checker.check(p) for p in properties]
