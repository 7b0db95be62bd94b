"""Straight-line programs: a rational function kept as the arithmetic that computes it, unexpanded.

Some closed forms are too large to write down: ij7's ``P=? [F "stable"]`` has a numerator of
some 10^10 terms. Its state elimination, though, is a few ten thousand + - * / on the lumped
chain's transition functions. Recorded one instruction per operation, over earlier registers, it
is the same rational function: exact at a rational point in exact arithmetic, and in floating
point it rounds as a numeric solver would (Storm's, to ~1e-16 relative on ij7). Its size is the
elimination's work, not the expanded form's.

Registers: the parameters (``0 .. n-1``), then the program's constants, then one per instruction.
Instructions are hash-consed (one register per distinct operation), and the obvious identities
(``x·1``, ``x+0``, ``0·x``, ``x−x``, ``x/x``, constants with constants) are applied as they are
made: as rational functions they are exact, so a divisor that is identically zero is still
found out (``P / (P − P)`` is an error, as in the closed form).

Unlike a closed form, a program keeps every division of the elimination: at a point where a
self-loop's probability is 1 (a region's edge) it is 0/0 (nan, and ``run`` divides by zero)
although the reduced function is finite there.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from typing import Any, NamedTuple

OPS = "+-*/"
FORMS = ("closed", "program")  # what a compile records: expanded rational functions, or programs
Instruction = tuple[str, int, int]  # op, left register, right register


class Program(NamedTuple):
    """One function: ``constants`` follow the ``nvars`` parameters as registers; ``output`` is the
    register that holds the value."""

    nvars: int
    constants: tuple[Fraction, ...]
    instructions: tuple[Instruction, ...]
    output: int


def run(program: Program, values: Sequence[Any], constant: Callable[[Fraction], Any] = Fraction) -> Any:
    """The program's value with ``values`` for the parameters and ``constant(c)`` for each constant
    (Fractions: the exact value at a rational point; ``float``: the floating-point one)."""
    regs = [*values, *(constant(c) for c in program.constants)]
    for op, a, b in program.instructions:
        regs.append(_apply(op, regs[a], regs[b]))
    return regs[program.output]


def _apply(op: str, x: Any, y: Any) -> Any:
    return x + y if op == "+" else x - y if op == "-" else x * y if op == "*" else x / y


class Builder:
    """Makes the instructions of everything one engine records (shared across its properties),
    and hands out each function's own program (``program``)."""

    def __init__(self, nvars: int) -> None:
        self.nvars = nvars
        # a register is ("x", i) for a parameter, ("c", value) for a constant, (op, a, b) otherwise
        self.made: list[tuple[Any, ...]] = [("x", i) for i in range(nvars)]
        self._index: dict[tuple[Any, ...], int] = {r: i for i, r in enumerate(self.made)}
        self._converted: dict[Any, Node] = {}  # a transition's rational function, converted once

    def node(self, made: tuple[Any, ...]) -> Node:
        i = self._index.get(made)
        if i is None:
            i = self._index[made] = len(self.made)
            self.made.append(made)
        return Node(self, i)

    def const(self, value: int | Fraction) -> Node:
        return self.node(("c", Fraction(value)))

    def constant_of(self, i: int) -> Fraction | None:
        made = self.made[i]
        return made[1] if made[0] == "c" else None

    def op(self, op: str, a: int, b: int) -> Node:
        """``a op b``, simplified where that is exact and free."""
        x, y = self.constant_of(a), self.constant_of(b)
        if x is not None and y is not None and not (op == "/" and y == 0):
            return self.const(_apply(op, x, y))
        if (op == "+" and x == 0) or (op == "*" and x == 1):
            return Node(self, b)
        if (op in "+-" and y == 0) or (op in "*/" and y == 1):
            return Node(self, a)
        if op == "*" and (x == 0 or y == 0):
            return self.const(0)
        if a == b and (op == "-" or (op == "/" and x != 0)):  # x - x, x / x: as rational functions
            return self.const(0 if op == "-" else 1)
        if op in "+*" and a > b:  # commutative: one register for both orders
            a, b = b, a
        return self.node((op, a, b))

    def of(self, value: Any) -> Node:
        """A node for a number, a node, or a ``RatFunc`` (its terms, powers made by squaring)."""
        if isinstance(value, Node):
            return value
        if isinstance(value, (int, Fraction)):
            return self.const(value)
        node = self._converted.get(value)
        if node is None:
            node = self._converted[value] = self._polynomial(value.numerator_terms()) / \
                self._polynomial(value.denominator_terms())
        return node

    def _polynomial(self, terms: Mapping[tuple[int, ...], Fraction]) -> Node:
        total = self.const(0)
        for exponents, c in sorted(terms.items()):
            term = self.const(c)
            for v, e in enumerate(exponents):
                if e:
                    term = term * self._power(v, e)
            total = total + term
        return total

    def _power(self, v: int, e: int) -> Node:
        if e == 1:
            return Node(self, v)
        half = self._power(v, e // 2)
        square = half * half
        return square * Node(self, v) if e % 2 else square

    def program(self, node: Node) -> Program:
        """The instructions ``node`` depends on, renumbered: parameters, constants, instructions."""
        needed: set[int] = set()
        stack = [node.index]
        while stack:
            i = stack.pop()
            if i in needed or i < self.nvars:
                continue
            needed.add(i)
            made = self.made[i]
            if made[0] != "c":
                stack.extend(made[1:])
        constants = sorted(i for i in needed if self.made[i][0] == "c")
        steps = sorted(i for i in needed if self.made[i][0] != "c")
        where = {i: i for i in range(self.nvars)}
        where.update({i: self.nvars + k for k, i in enumerate(constants)})
        where.update({i: self.nvars + len(constants) + k for k, i in enumerate(steps)})
        instructions = tuple((self.made[i][0], where[self.made[i][1]], where[self.made[i][2]]) for i in steps)
        return Program(self.nvars, tuple(self.made[i][1] for i in constants), instructions, where[node.index])


class Node:
    """A register of a ``Builder``: the value type the elimination runs on in program form (+ - * /
    with nodes, ``RatFunc``s and numbers; equal when the same register)."""

    __slots__ = ("builder", "index")

    def __init__(self, builder: Builder, index: int) -> None:
        self.builder = builder
        self.index = index

    def _with(self, op: str, other: Any, reflected: bool = False) -> Node:
        o = self.builder.of(other).index
        a, b = (o, self.index) if reflected else (self.index, o)
        return self.builder.op(op, a, b)

    def __add__(self, other: Any) -> Node:
        return self._with("+", other)

    def __radd__(self, other: Any) -> Node:
        return self._with("+", other, True)

    def __sub__(self, other: Any) -> Node:
        return self._with("-", other)

    def __rsub__(self, other: Any) -> Node:
        return self._with("-", other, True)

    def __mul__(self, other: Any) -> Node:
        return self._with("*", other)

    def __rmul__(self, other: Any) -> Node:
        return self._with("*", other, True)

    def __truediv__(self, other: Any) -> Node:
        return self._with("/", other)

    def __rtruediv__(self, other: Any) -> Node:
        return self._with("/", other, True)

    def __neg__(self) -> Node:
        return self._with("-", 0, True)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Node) and other.index == self.index

    def __hash__(self) -> int:
        return hash(self.index)

    def is_zero(self) -> bool:
        return self.builder.constant_of(self.index) == 0

    def is_constant(self) -> bool:
        return self.builder.constant_of(self.index) is not None

    def constant_value(self) -> Fraction | None:
        return self.builder.constant_of(self.index)
