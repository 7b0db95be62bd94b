"""Reachable state space of a PRISM DTMC, breadth-first, with PRISM's and Storm's semantics.

In each state the enabled choices are: every enabled command without an action, and for every
action each combination of one enabled command per module that has the action in its alphabet
(none if some such module has no enabled command). The chain picks one of the choices uniformly,
as PRISM and Storm do for DTMCs; the probability of a synchronised combination is the product.
Branches of probability 0 are dropped (as Storm does). A state without choices (deadlock) gets
a self-loop and a warning, and reward 0 there (as Storm does: the added self-loop earns nothing,
so reward properties agree with Storm). Boolean variables are 0/1 in the state tuples.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from fractions import Fraction

from radrv.dtmc import ExplicitDTMC
from radrv.errors import Pos, RadrvError
from radrv.prism import ast
from radrv.prism.compile import Code, Compiler, Fn
from radrv.prism.constants import coerce_constant, show_number
from radrv.prism.exprs import walk
from radrv.prism.semantics import Scope, check_model

Progress = Callable[[int, int], None]  # (states explored, states found)
_PROGRESS_EVERY = 20000
INT_MIN, INT_MAX = -(2**31), 2**31 - 1  # PRISM's int range
# Reachable states a build stops at, with an error (measured: 0.37 KB each with one variable, more
# with more): a model that explodes fails in seconds instead of filling memory.
MAX_STATES = 2_000_000
_MAX_INIT_VALUATIONS = 10**7  # init...endinit is solved by enumerating all valuations
_MAX_DISPATCH = 4096  # the largest variable range a dispatch table covers

# a compiled update: probability code, and (slot, value code, low, high, name) per assignment
_Assign = tuple[int, Callable[[tuple[int, ...]], object], int, int, str]


def _is_number(v: object) -> bool:
    return isinstance(v, int | Fraction)


class _Constants:
    """Values of the model's constants, from its definitions, the given values and parameters."""

    def __init__(self, scope: Scope, given: Mapping[str, object], parameters: Mapping[str, object]) -> None:
        self.scope = scope
        self.parameters = dict(parameters)
        self.values: dict[str, object] = {}
        self._busy: set[str] = set()
        missing = []
        used = _used_names(scope.model)
        for c in scope.model.constants:
            if c.name in given and c.name in self.parameters:
                raise RadrvError(f"{c.name} is given both as a constant and as a parameter")
            if c.value is not None and (c.name in given or c.name in self.parameters):
                raise RadrvError(f"constant {c.name} is already defined in the model", c.pos)
            if c.name in given:
                self.values[c.name] = coerce_constant(c.name, c.type, given[c.name])
            elif c.name in self.parameters:
                if c.type != "double":
                    raise RadrvError(f"parameter {c.name} must be a double constant, not {c.type}", c.pos)
            elif c.value is None and c.name in used:
                missing.append(c)
        if missing:
            names = ", ".join(c.name for c in missing)
            plural = "s" if len(missing) > 1 else ""
            raise RadrvError(f"undefined constant{plural} {names}: give a value with --const", missing[0].pos)
        for name, value in given.items():  # constants of property files, and extra ones
            if name in scope.variables or name in scope.formulas:
                raise RadrvError(f"--const {name}: {name} is not a constant of the model")
            if name not in scope.constants:
                self.values[name] = coerce_constant(name, None, value)
        formulas = {f.name: f.expr for f in scope.model.formulas}
        self.compiler = Compiler({}, self.value, formulas, self.is_param)

    def is_param(self, v: object) -> bool:
        return not isinstance(v, bool | int | Fraction)

    def value(self, name: str, pos: Pos) -> object:
        if name in self.values:
            return self.values[name]
        if name in self.parameters:
            return self.parameters[name]
        const = self.scope.constants.get(name)
        if const is None or const.value is None:
            raise RadrvError(f"undefined constant {name}", pos)
        if name in self._busy:
            raise RadrvError(f"constant {name} is defined in terms of itself", const.pos)
        self._busy.add(name)
        code = self.compiler.compile(const.value)
        self._busy.discard(name)
        value = code.constant
        if const.type == "double" and type(value) is int:
            value = Fraction(value)
        if const.type == "int" and type(value) is int:
            _check_int(value, f"constant {name}", const.pos)
        self.values[name] = value
        return value

    def evaluate_int(self, e: ast.Expr, what: str) -> int:
        self.forbid_params(e, what)
        return int(self.compiler.compile(e).constant)  # type: ignore[call-overload]

    def forbid_params(self, e: ast.Expr, what: str) -> None:
        """Refuse a parameter used in ``e`` (directly, or through a constant or formula)."""
        found = self._first_param(e, set())
        if found is not None:
            subject, pos = found
            raise RadrvError(f"{subject} cannot be used in {what}: parameters may appear only in "
                             "probabilities and rewards", pos)

    def _first_param(self, e: ast.Expr, seen: set[str]) -> tuple[str, Pos] | None:
        """('parameter p' or 'constant q (which uses parameter p)', where it is used), or None."""
        for node in walk(e):
            if not isinstance(node, ast.Ident) or node.name in seen:
                continue
            seen.add(node.name)
            if node.name in self.parameters:
                return f"parameter {node.name}", node.pos
            const = self.scope.constants.get(node.name)
            formula = self.scope.formulas.get(node.name)
            inner = const.value if const is not None else formula.expr if formula is not None else None
            found = None if inner is None else self._first_param(inner, seen)
            if found is not None:
                kind = "constant" if const is not None else "formula"
                return f"{kind} {node.name} (which uses {found[0].split(' (')[0]})", node.pos
        return None



class _Command:
    __slots__ = ("action", "checked", "cmd", "guard", "updates")

    def __init__(self, cmd: ast.Command, guard: Callable, updates: list) -> None:
        self.cmd = cmd
        self.action = cmd.action
        self.guard = guard
        # constant probabilities that are valid need no check per state, and their zeros can go
        probs = [prob.constant for prob, _ in updates if prob.is_constant]
        self.checked = (len(probs) == len(updates) and all(_is_number(p) and p >= 0 for p in probs)
                        and sum(probs) == 1)
        if self.checked:
            updates = [(prob, assigns) for prob, assigns in updates if prob.constant != 0]
        self.updates = updates  # [(prob code, [assign...])]


class _Dispatch:
    """Finds the enabled commands of a list, testing only those whose guard can hold given the value
    of one variable (the one most guards pin with a conjunct ``v=c``, ``b`` or ``!b``)."""

    __slots__ = ("commands", "lo", "slot", "table")

    def __init__(self, commands: list[_Command], pins: list[dict[int, int]], bounds: list[tuple[int, int]]):
        self.commands = commands
        self.table: list[list[_Command]] | None = None
        self.slot, self.lo = 0, 0
        counts = Counter(slot for pinned in pins for slot in pinned)
        if not counts:
            return
        slot, n = counts.most_common(1)[0]
        lo, hi = bounds[slot]
        if n < 2 or hi - lo >= _MAX_DISPATCH:
            return
        self.slot, self.lo = slot, lo
        self.table = [[c for c, pinned in zip(commands, pins, strict=True) if pinned.get(slot, v) == v]
                      for v in range(lo, hi + 1)]

    def enabled(self, s: tuple[int, ...]) -> list[_Command]:
        candidates = self.commands if self.table is None else self.table[s[self.slot] - self.lo]
        return [c for c in candidates if c.guard(s)]


class _Builder:
    def __init__(self, model: ast.Model, constants: Mapping[str, object],
                 parameters: Mapping[str, object] | None) -> None:
        self.model = model
        self.scope = check_model(model)
        self.consts = _Constants(self.scope, constants, parameters or {})
        self.variables = self.scope.variable_order()
        self.names = tuple(v.name for v in self.variables)
        self.slots = {name: i for i, name in enumerate(self.names)}
        self.bounds = [self._bounds(v) for v in self.variables]
        self.formulas = {f.name: f.expr for f in model.formulas}
        self.compiler = Compiler(self.slots, self.consts.value, self.formulas, self.consts.is_param)

    # -- compilation
    def _bounds(self, v: ast.Variable) -> tuple[int, int]:
        if v.type == "bool":
            return 0, 1
        assert v.low is not None and v.high is not None
        lo = self.consts.evaluate_int(v.low, f"the bounds of variable {v.name}")
        hi = self.consts.evaluate_int(v.high, f"the bounds of variable {v.name}")
        if lo > hi:
            raise RadrvError(f"variable {v.name} has an empty range [{lo}..{hi}]", v.pos)
        _check_int(lo, f"the lower bound of variable {v.name}", v.pos)
        _check_int(hi, f"the upper bound of variable {v.name}", v.pos)
        return lo, hi

    def state_code(self, e: ast.Expr, what: str) -> Code:
        self.consts.forbid_params(e, what)
        return self.compiler.compile(e)

    def _assign(self, a: ast.Assignment) -> _Assign:
        slot = self.slots[a.var]
        code = self.state_code(a.expr, f"the update of {a.var}")
        lo, hi = self.bounds[slot]
        f = code.fn
        if self.variables[slot].type == "bool":
            return slot, (lambda s: 1 if f(s) else 0), 0, 1, a.var
        if any(isinstance(n, ast.Call) and n.func == "pow" for n in walk(a.expr)):
            return slot, (lambda s: _integral(f(s))), lo, hi, a.var  # pow(2, -1) is not an int
        return slot, f, lo, hi, a.var

    def pins(self, guard: ast.Expr) -> dict[int, int]:
        """slot -> value for the conjuncts ``v=c``, ``b`` and ``!b`` of a guard: values it requires."""
        pinned: dict[int, int] = {}
        todo = [guard]
        while todo:
            e = todo.pop()
            if isinstance(e, ast.Binary) and e.op == "&":
                todo += [e.left, e.right]
            elif isinstance(e, ast.Ident) and e.name in self.slots:
                pinned.setdefault(self.slots[e.name], 1)  # a boolean variable
            elif isinstance(e, ast.Unary) and e.op == "!" and isinstance(e.operand, ast.Ident) \
                    and e.operand.name in self.slots:
                pinned.setdefault(self.slots[e.operand.name], 0)
            elif isinstance(e, ast.Binary) and e.op == "=":
                for var, other in ((e.left, e.right), (e.right, e.left)):
                    if isinstance(var, ast.Ident) and var.name in self.slots \
                            and self.scope.uses_variables(other) is None:
                        value = self.consts.compiler.compile(other).constant
                        if isinstance(value, int | Fraction) and value == int(value):
                            pinned.setdefault(self.slots[var.name], int(value))
                        break
        return pinned

    def commands(self) -> tuple[_Dispatch, list[tuple[str, list[_Dispatch]]]]:
        """Unlabelled commands, and per action the commands of each module in its alphabet."""
        local: list[tuple[_Command, dict[int, int]]] = []
        by_action: dict[str, list[list[tuple[_Command, dict[int, int]]]]] = {}
        for m in self.model.modules:
            per_action: dict[str, list[tuple[_Command, dict[int, int]]]] = {}
            for cmd in m.commands:
                group = local if cmd.action is None else per_action.setdefault(cmd.action, [])
                guard = self.state_code(cmd.guard, "a guard")
                if guard.is_constant and not guard.constant:
                    continue  # never enabled (its action stays in the module's alphabet)
                updates = [(self.compiler.compile(u.prob), [self._assign(a) for a in u.assignments])
                           for u in cmd.updates]
                group.append((_Command(cmd, guard.fn, updates), self.pins(cmd.guard)))
            for action, cmds in per_action.items():
                by_action.setdefault(action, []).append(cmds)

        def dispatch(pairs: list[tuple[_Command, dict[int, int]]]) -> _Dispatch:
            return _Dispatch([c for c, _ in pairs], [p for _, p in pairs], self.bounds)

        return dispatch(local), [(a, [dispatch(g) for g in groups]) for a, groups in by_action.items()]

    # -- initial states
    def initial_states(self) -> list[tuple[int, ...]]:
        if self.model.init is None:
            state = []
            for v, (lo, hi) in zip(self.variables, self.bounds, strict=True):
                if v.init is None:
                    state.append(lo)
                    continue
                self.consts.forbid_params(v.init, f"the initial value of {v.name}")
                value = self.consts.compiler.compile(v.init)
                x = int(bool(value.constant)) if v.type == "bool" else value.constant
                if not lo <= x <= hi:  # type: ignore[operator]
                    raise RadrvError(f"the initial value {x} of {v.name} is outside its range [{lo}..{hi}]",
                                     v.init.pos)
                state.append(x)  # type: ignore[arg-type]
            return [tuple(state)]
        pred = self.state_code(self.model.init, "init...endinit").fn
        ranges = [range(lo, hi + 1) for lo, hi in self.bounds]
        size = math.prod(len(r) for r in ranges)
        if size > _MAX_INIT_VALUATIONS:
            raise RadrvError(f"init...endinit would need {size} valuations to be tried; at most "
                             f"{_MAX_INIT_VALUATIONS} are supported", self.model.init.pos)
        states = [s for s in itertools.product(*ranges) if pred(s)]
        if not states:
            raise RadrvError("init...endinit is satisfied by no state", self.model.init.pos)
        return states

    # -- exploration
    def describe(self, state: tuple[int, ...]) -> str:
        parts = []
        for v, x in zip(self.variables, state, strict=True):
            parts.append(f"{v.name}={'true' if x else 'false'}" if v.type == "bool" else f"{v.name}={x}")
        return ", ".join(parts)

    def choices(self, s: tuple[int, ...], local: _Dispatch,
                sync: list[tuple[str, list[_Dispatch]]]) -> list[tuple[str | None, list]]:
        """The enabled choices in ``s`` as (action, branches)."""
        choices: list[tuple[str | None, list]] = [(None, self.outcomes(c, s)) for c in local.enabled(s)]
        for action, groups in sync:
            enabled = []
            for group in groups:
                here = group.enabled(s)
                if not here:
                    break
                enabled.append(here)
            else:
                for combo in itertools.product(*enabled):
                    choices.append((action, self.combine(combo, s)))
        return choices

    def guard_error(self, s: tuple[int, ...], commands: list[_Command], err: Exception) -> RadrvError:
        """Name the command whose guard could not be evaluated in ``s``."""
        for c in commands:
            try:
                c.guard(s)
            except _EVALUATION_ERRORS:
                return self.error(c, s, f"cannot evaluate the guard: {_reason(err)}")
        return RadrvError(f"in state ({self.describe(s)}): {_reason(err)}")

    def outcomes(self, c: _Command, s: tuple[int, ...]) -> list[tuple[object, list[tuple[int, object]]]]:
        """The branches of command ``c`` in state ``s`` as (probability, [(slot, value)])."""
        result = []
        total: object = 0
        for prob, assigns in c.updates:
            try:
                p = prob.fn(s)
                changes = [(slot, f(s)) for slot, f, _, _, _ in assigns]
            except _EVALUATION_ERRORS as err:
                raise self.error(c, s, _reason(err)) from None
            for (_, value), (_, _, lo, hi, name) in zip(changes, assigns, strict=True):
                if not lo <= value <= hi:  # type: ignore[operator]
                    raise self.error(c, s, f"update sets {name}={value}, outside its range [{lo}..{hi}]")
            if not c.checked:
                total = total + p  # type: ignore[operator]
                if _is_number(p):
                    if p < 0:  # type: ignore[operator]
                        raise self.error(c, s, f"negative probability {_show(p)}")
                    if p == 0:
                        continue
            result.append((p, changes))
        if not c.checked and not total == 1:
            raise self.error(c, s, f"probabilities sum to {_show(total)}, not 1")
        return result

    def combine(self, commands: tuple[_Command, ...], s: tuple[int, ...]) -> list:
        """Synchronise several commands: multiply branch probabilities, join their assignments."""
        result = []
        for combo in itertools.product(*(self.outcomes(c, s) for c in commands)):
            p: object = 1
            changes: list[tuple[int, object]] = []
            for q, ch in combo:
                p = p * q  # type: ignore[operator]
                changes.extend(ch)
            if len({slot for slot, _ in changes}) < len(changes):
                slots = [slot for slot, _ in changes]
                twice = next(self.names[x] for x in slots if slots.count(x) > 1)
                raise self.error(commands[-1], s, f"synchronised commands [{commands[0].action}] "
                                                  f"both assign {twice}")
            result.append((p, changes))
        return result

    def error(self, c: _Command, s: tuple[int, ...], message: str) -> RadrvError:
        return RadrvError(f"in state ({self.describe(s)}): {message}", c.cmd.pos)

    def too_many(self, explored: int, limit: int) -> RadrvError:
        """The state-space limit reached: say which variables make the space so large."""
        widest = max(range(len(self.names)), key=lambda i: self.bounds[i][1] - self.bounds[i][0])
        lo, hi = self.bounds[widest]
        v = self.variables[widest]
        return RadrvError(f"more than {limit:,} reachable states ({explored:,} explored): {len(self.names)} "
                          f"variables, the widest {v.name} [{lo}..{hi}]; reduce the constants or raise "
                          "--max-states", v.pos)

    def build(self, progress: Progress | None, max_states: int) -> ExplicitDTMC:
        local, sync = self.commands()
        initial = self.initial_states()
        index: dict[tuple[int, ...], int] = {s: i for i, s in enumerate(initial)}
        states: list[tuple[int, ...]] = list(initial)
        rows: list[dict[int, object]] = []
        deadlocks: list[int] = []
        choice_actions: list[list[str | None]] = []
        trans_rewards = any(item.action is not None for r in self.model.rewards for item in r.items)
        k = 0
        while k < len(states):
            s = states[k]
            try:
                choices = self.choices(s, local, sync)
            except _EVALUATION_ERRORS as err:
                everything = [*local.commands, *(c for _, groups in sync for g in groups for c in g.commands)]
                raise self.guard_error(s, everything, err) from None
            row: dict[int, object] = {}
            if not choices:
                deadlocks.append(k)
                row[k] = Fraction(1)
            weight = Fraction(1, len(choices)) if len(choices) > 1 else None
            for _, branches in choices:
                for p, changes in branches:
                    t = list(s)
                    for slot, value in changes:
                        t[slot] = value  # type: ignore[assignment]
                    target = tuple(t)
                    j = index.get(target)
                    if j is None:
                        if len(states) >= max_states:
                            raise self.too_many(k, max_states)
                        j = index[target] = len(states)
                        states.append(target)
                    q = p if weight is None else p * weight  # type: ignore[operator]
                    row[j] = row[j] + q if j in row else q  # type: ignore[operator]
            rows.append({j: _exact(v) for j, v in row.items()})
            if trans_rewards:
                choice_actions.append([a for a, _ in choices])
            k += 1
            if progress is not None and k % _PROGRESS_EVERY == 0:
                progress(k, len(states))
        if progress is not None:
            progress(k, len(states))
        if deadlocks:
            warnings.warn(f"{len(deadlocks)} deadlock state(s) given a self-loop, e.g. "
                          f"({self.describe(states[deadlocks[0]])})", stacklevel=3)
        dtmc: ExplicitDTMC = ExplicitDTMC(
            variables=self.names, states=states, initial=list(range(len(initial))), rows=rows,
            deadlocks=deadlocks)
        self.rewards(dtmc, choice_actions)
        self.attach_evaluators(dtmc)
        return dtmc

    # -- rewards
    def rewards(self, dtmc: ExplicitDTMC, choice_actions: list[list[str | None]]) -> None:
        for i, r in enumerate(self.model.rewards):
            name = r.name if r.name is not None else ("" if i == 0 else str(i + 1))
            items = [(it, self.state_code(it.guard, "a reward guard").fn, self.compiler.compile(it.value).fn)
                     for it in r.items]
            state_items = [(it, g, v) for it, g, v in items if it.action is None]
            by_action: dict[str | None, list[tuple[ast.RewardItem, Fn, Fn]]] = {}
            for it, g, v in items:
                if it.action is not None:  # "[] guard : r" rewards the unlabelled commands
                    by_action.setdefault(it.action or None, []).append((it, g, v))
            deadlocks = set(dtmc.deadlocks)
            dtmc.state_rewards[name] = [
                Fraction(0) if k in deadlocks else _exact(self.reward(state_items, s))
                for k, s in enumerate(dtmc.states)
            ]
            values: list[object] = []
            for k, s in enumerate(dtmc.states):
                actions = choice_actions[k] if by_action else []
                total: object = 0
                for action in actions:
                    total = total + self.reward(by_action.get(action, []), s)  # type: ignore[operator]
                if len(actions) > 1:
                    total = total * Fraction(1, len(actions))  # type: ignore[operator]
                values.append(_exact(total))
            dtmc.transition_rewards[name] = values

    def reward(self, items: list[tuple[ast.RewardItem, Fn, Fn]], s: tuple[int, ...]) -> object:
        """The sum of the values of ``items`` whose guard holds in ``s`` (errors name the item)."""
        total: object = 0
        for item, guard, value in items:
            try:
                if guard(s):
                    total = total + value(s)  # type: ignore[operator]
            except _EVALUATION_ERRORS as err:
                raise RadrvError(f"in state ({self.describe(s)}): cannot evaluate the reward: {_reason(err)}",
                                 item.pos) from None
        return total

    # -- state formulas and constant expressions for the checkers
    def satisfying(self, f: Fn, states: list[tuple[int, ...]], pos: Pos) -> frozenset[int]:
        """The indices of the states where ``f`` holds (an evaluation error names the state)."""
        members: list[int] = []
        for i, s in enumerate(states):
            try:
                if f(s):
                    members.append(i)
            except _EVALUATION_ERRORS as err:
                message = f"in state ({self.describe(s)}): cannot evaluate: {_reason(err)}"
                raise RadrvError(message, pos) from None
        return frozenset(members)

    def attach_evaluators(self, dtmc: ExplicitDTMC) -> None:
        labels = {lab.name: lab.expr for lab in self.model.labels}
        special = {"init": frozenset(dtmc.initial), "deadlock": frozenset(dtmc.deadlocks)}
        cache: dict[ast.Expr, frozenset[int]] = {}

        def label(ref: ast.LabelRef) -> Code:
            if ref.name in labels:
                return prop_compiler.compile(labels[ref.name])
            if ref.name in special:
                members = special[ref.name]
                slot_of = index_of
                return Code(lambda s: slot_of[s] in members)
            raise RadrvError(f"undefined label \"{ref.name}\"", ref.pos)

        index_of = {s: i for i, s in enumerate(dtmc.states)}
        prop_compiler = Compiler(self.slots, self.consts.value, self.formulas, self.consts.is_param, label)

        def sat(e: ast.Expr) -> frozenset[int]:
            if e not in cache:
                self.consts.forbid_params(e, "a state formula")
                code = prop_compiler.compile(e)
                if code.is_constant:
                    cache[e] = frozenset(range(len(dtmc.states))) if code.constant else frozenset()
                else:
                    cache[e] = self.satisfying(code.fn, dtmc.states, e.pos)
            return cache[e]

        def value_of(e: ast.Expr) -> object:
            code = Compiler({}, self.consts.value, self.formulas, self.consts.is_param).compile(e)
            return code.constant

        dtmc.sat = sat
        dtmc.value_of = value_of


def _model_expressions(model: ast.Model) -> Iterator[ast.Expr]:
    for v in [*model.globals, *(v for m in model.modules for v in m.variables)]:
        yield from (e for e in (v.low, v.high, v.init) if e is not None)
    for m in model.modules:
        for c in m.commands:
            yield c.guard
            for u in c.updates:
                yield u.prob
                yield from (a.expr for a in u.assignments)
    yield from (f.expr for f in model.formulas)
    yield from (lab.expr for lab in model.labels)
    yield from (e for r in model.rewards for item in r.items for e in (item.guard, item.value))
    if model.init is not None:
        yield model.init


def _used_names(model: ast.Model) -> set[str]:
    """Identifiers the model uses, through constant definitions too (unused constants may stay open)."""
    values = {c.name: c.value for c in model.constants}
    todo = [n.name for e in _model_expressions(model) for n in walk(e) if isinstance(n, ast.Ident)]
    used: set[str] = set()
    while todo:
        name = todo.pop()
        if name in used:
            continue
        used.add(name)
        value = values.get(name)
        if value is not None:
            todo.extend(n.name for n in walk(value) if isinstance(n, ast.Ident))
    return used


_EVALUATION_ERRORS = (ZeroDivisionError, ValueError, OverflowError)  # what a state's values can raise


def _reason(err: Exception) -> str:
    return "division by zero" if isinstance(err, ZeroDivisionError) else str(err)


def _integral(value: object) -> int:
    if isinstance(value, Fraction) and value.denominator != 1:
        raise ValueError(f"an int variable cannot take the value {show_number(value)}")
    return int(value)  # type: ignore[call-overload]


def _exact(v: object) -> object:
    return Fraction(v) if type(v) is int else v


def _show(v: object) -> str:
    return show_number(v) if isinstance(v, int | Fraction) else str(v)


def _check_int(value: int, what: str, pos: Pos) -> None:
    """PRISM's ints are 32-bit: a larger value is an error there, and here too."""
    if not INT_MIN <= value <= INT_MAX:
        raise RadrvError(f"{what} is {value}, outside PRISM's 32-bit int range [{INT_MIN}..{INT_MAX}]", pos)


def build_dtmc(
    model: ast.Model,
    constants: Mapping[str, object],
    parameters: Mapping[str, object] | None = None,
    progress: Progress | None = None,
    max_states: int = MAX_STATES,
) -> ExplicitDTMC:
    """Build the reachable DTMC of ``model`` for the given constant values.

    ``parameters`` maps undefined double constants to opaque values (e.g. rational functions)
    that support ``+ - * /`` with ints, Fractions and each other and ``==``: they may appear in
    probabilities and rewards only; then "sums to 1" is checked symbolically and negativity is not.
    ``progress(explored, found)`` is called every few thousand states. More than ``max_states``
    reachable states is an error naming the widest variable (memory stays bounded).
    """
    return _Builder(model, constants, parameters).build(progress, max_states)



