"""Fast floating-point evaluation of fixed rational functions: multivariate Horner schemes turned
into one straight-line Python function.

A runtime update is a handful of float operations per term; Python pays ~15 ns for each such
operation inside a function but ~100 ns when an interpreter loop (or numpy call overhead) drives
it. So the functions are turned into a Python function *object*: its syntax tree is built node
by node from the parsed terms (argument and local names chosen here, coefficients as float
constants, exponents as structure, result keys as string constants), compiled, and bound with no
builtins, without ``exec``/``eval``. No text from an artifact is ever parsed as code, so loading
stays "parse data only".

Properties are products of shared irreducible factors (``scale · Π f^e / Π g^e``): the factors
common to several properties (denominators of the same chain, mostly) are evaluated once per
update. A property compiled in program form (``radrv.param.program``) becomes its instructions,
one assignment each, in the same function. The same function accepts numpy arrays, which gives
the vectorised path, and complex numbers, which gives gradients (``Artifact.gradient``).
Horner's rule keeps rounding error small (Higham, *Accuracy and Stability of Numerical
Algorithms*, 2002, §5.1); the tests hold every path to 1e-12 relative against exact values.
"""

from __future__ import annotations

import ast
import functools
import itertools
import math
import types
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from typing import Any

import msgspec

from radrv.errors import RadrvError
from radrv.param.program import Program

Terms = Mapping[tuple[int, ...], Fraction]
Powers = set[tuple[str, int]]  # (variable, exponent >= 2) a function uses


class Product(msgspec.Struct, frozen=True):
    """``scale · Π factors[i]^e (numerator) / Π factors[j]^e (denominator)``."""

    scale: Fraction
    numerator: tuple[tuple[int, int], ...]
    denominator: tuple[tuple[int, int], ...]


def point_function(
    keys: Sequence[str], products: Sequence[Product | None], factors: Sequence[Terms], names: Sequence[str],
    programs: Sequence[Program | None] = (),
) -> Callable[[Mapping[str, Any]], dict[str, Any]]:
    """``f(point) -> {key: value}``: a property's value is its product of factors, or its program
    (``programs[i]``, when given), or infinite (neither). ``point`` maps each of ``names`` to a
    float (or a numpy array)."""
    powers: Powers = set()
    body = _factor_values(factors, products, names, powers)
    values = []
    for i, product in enumerate(products):
        program = programs[i] if programs else None
        if program is not None:
            values.append(_program_steps(program, f"r{i}_", body))
        else:
            values.append(_const(float("inf")) if product is None else _product(product))
    body.append(_Return(_dict(keys, values)))
    return _function(_load_point(names) + _powers_first(powers) + body)


def _program_steps(program: Program, prefix: str, body: list[ast.stmt]) -> ast.expr:
    """The program's instructions as assignments appended to ``body`` (its registers named
    ``prefix`` + number); the expression of its output."""
    regs: list[ast.expr] = [_name(f"x{i}") for i in range(program.nvars)]
    regs += [_const(_float(c)) for c in program.constants]
    ops = {"+": _ADD, "-": _SUB, "*": _MULT, "/": _DIV}
    for op, a, b in program.instructions:
        name = f"{prefix}{len(regs)}"
        body.append(_assign(name, _bin(regs[a], ops[op], regs[b])))
        regs.append(_name(name))
    return regs[program.output]


def straight_line(
    outputs: Sequence[tuple[Terms, Terms | None]], nvars: int
) -> Callable[..., tuple[Any, ...]]:
    """``f(x0, ..., x{n-1})`` returning one value per output: ``num / den`` for a pair, the
    polynomial itself when ``den`` is None (for callers with positional points)."""
    names = [f"x{i}" for i in range(nvars)]
    body: list[ast.stmt] = []
    results: list[ast.expr] = []
    powers: Powers = set()
    for num, den in outputs:
        top = _horner(dict(num), names, body, powers)
        results.append(top if den is None else _bin(top, _DIV, _horner(dict(den), names, body, powers)))
    body.append(_Return(_Tuple(results, ast.Load())))
    return _function(_powers_first(powers) + body, names)


def _powers_first(powers: Powers) -> list[ast.stmt]:
    """The assignments computing each power of a variable once, by repeated squaring
    (``x_5 = x_3 * x_2``): a closed form raises the same few variables to the same few powers
    hundreds of times, and numpy's ``power`` for an exponent other than 2 costs as much as ~15
    multiplications per element (Python's, for a float, several)."""
    defined: Powers = set()
    first: list[ast.stmt] = []

    def name(x: str, k: int) -> str:
        if k == 1:
            return x
        if (x, k) not in defined:
            half = k // 2
            left, right = name(x, k - half), name(x, half)
            first.append(_assign(f"{x}_{k}", _bin(_name(left), _MULT, _name(right))))
            defined.add((x, k))
        return f"{x}_{k}"

    for x, k in sorted(powers):
        name(x, k)
    return first


# --- building the syntax tree ---------------------------------------------------------------------


def _function(body: list[ast.stmt], args: Sequence[str] = ("point",)) -> Callable[..., Any]:
    func = _FunctionDef(
        name="evaluate",
        args=ast.arguments(
            posonlyargs=[], args=[_Arg(a) for a in args], kwonlyargs=[], kw_defaults=[], defaults=[]
        ),
        body=body,
        decorator_list=[],
        returns=None,
    )
    module = ast.Module(body=[func], type_ignores=[])
    code = compile(module, "<radrv closed forms>", "exec")
    inner = next(c for c in code.co_consts if isinstance(c, types.CodeType))
    return types.FunctionType(inner, {"__builtins__": {}})


class _Located:
    """Every node's location, as class attributes: the compiler reads them like instance ones, and
    a node made without them costs a third (a closed form is thousands of nodes)."""

    lineno = end_lineno = 1
    col_offset = end_col_offset = 0


class _BinOp(_Located, ast.BinOp): ...
class _Constant(_Located, ast.Constant): ...
class _Name(_Located, ast.Name): ...
class _Assign(_Located, ast.Assign): ...
class _Subscript(_Located, ast.Subscript): ...
class _Dict(_Located, ast.Dict): ...
class _Tuple(_Located, ast.Tuple): ...
class _Return(_Located, ast.Return): ...
class _FunctionDef(_Located, ast.FunctionDef): ...
class _Arg(_Located, ast.arg): ...


def _bin(left: ast.expr, op: ast.operator, right: ast.expr) -> ast.BinOp:
    return _BinOp(left, op, right)


def _const(value: object) -> ast.Constant:
    return _Constant(value)


def _dict(keys: Sequence[str], values: Sequence[ast.expr]) -> ast.Dict:
    return _Dict([_const(k) for k in keys], list(values))


@functools.lru_cache(maxsize=4096)
def _name(n: str) -> ast.Name:
    """A variable read: one node per name, shared by every use (the compiler only reads the tree;
    a closed form reads the same few names thousands of times)."""
    return _Name(n, ast.Load())


# operators, one node each (as ast.parse itself shares them)
_ADD, _SUB, _MULT, _DIV, _POW = ast.Add(), ast.Sub(), ast.Mult(), ast.Div(), ast.Pow()


def _assign(target: str, value: ast.expr) -> ast.Assign:
    return _Assign([_Name(target, ast.Store())], value)


def _load_point(names: Sequence[str]) -> list[ast.stmt]:
    """``x0 = point['P2']`` ... (a missing parameter raises KeyError naming it)."""
    return [
        _assign(f"x{i}", _Subscript(_name("point"), _const(n), ast.Load()))
        for i, n in enumerate(names)
    ]


def _factor_values(
    factors: Sequence[Terms], products: Sequence[Product | None], names: Sequence[str],
    powers: Powers
) -> list[ast.stmt]:
    variables = [f"x{i}" for i in range(len(names))]
    used = sorted({i for p in products if p for i, _ in (*p.numerator, *p.denominator)})
    body: list[ast.stmt] = []
    for i in used:
        body.append(_assign(f"f{i}", _horner(dict(factors[i]), variables, body, powers)))
    return body


def _product(p: Product) -> ast.expr:
    def power(i: int, e: int) -> ast.expr:
        return _name(f"f{i}") if e == 1 else _bin(_name(f"f{i}"), _POW, _const(e))

    top: ast.expr = _const(_float(p.scale))
    for i, e in p.numerator:
        top = _bin(top, _MULT, power(i, e))
    if not p.denominator:
        return top
    bottom = power(*p.denominator[0])
    for i, e in p.denominator[1:]:
        bottom = _bin(bottom, _MULT, power(i, e))
    return _bin(top, _DIV, bottom)


CHAIN = 32  # Horner steps per expression; longer chains go through temporaries (bounded depth)


def _horner(terms: Terms, names: Sequence[str], body: list[ast.stmt], powers: Powers) -> ast.expr:
    """``Σ c·x^e`` as nested Horner form, splitting on the variable of highest degree first.
    Long chains (high degrees) are cut into assignments to temporaries appended to ``body``, so
    expression nesting, and the compiler's recursion, stays bounded. The powers of variables it
    uses are added to ``powers`` (``_powers_first`` computes them)."""
    return _nested({m: c for m, c in terms.items() if c}, names, body, powers)


def _nested(terms: Terms, names: Sequence[str], body: list[ast.stmt], powers: Powers) -> ast.expr:
    """``_horner`` of terms without zero coefficients (the groups of such terms have none)."""
    if not terms:
        return _const(0.0)
    if len(terms) == 1:
        return _monomial(*next(iter(terms.items())), names, powers)
    degrees = [max(column) for column in zip(*terms, strict=True)]
    top = max(degrees)
    if not top:
        return _const(_float(sum(terms.values())))
    v = degrees.index(top)  # the first variable of highest degree
    groups: dict[int, dict[tuple[int, ...], Fraction]] = {}
    head, tail = slice(0, v), slice(v + 1, None)
    for m, c in terms.items():
        e = m[v]
        group = groups.get(e)
        if group is None:
            group = groups[e] = {}
        group[(*m[head], 0, *m[tail])] = c
    exps = sorted(groups, reverse=True)
    acc = _nested(groups[exps[0]], names, body, powers)
    for k, (prev, e) in enumerate(itertools.pairwise(exps), start=1):
        acc = _bin(_times_power(acc, names[v], prev - e, powers), _ADD,
                   _nested(groups[e], names, body, powers))
        if k % CHAIN == 0:
            temp = f"t{len(body)}"
            body.append(_assign(temp, acc))
            acc = _name(temp)
    return _times_power(acc, names[v], exps[-1], powers)


def _monomial(m: tuple[int, ...], c: Fraction, names: Sequence[str], powers: Powers) -> ast.expr:
    """``c·x^m``, the tree ``_horner`` makes of one term (the same splits in the same order, so the
    same rounding), without its recursion: most of its calls are single terms."""
    degrees = list(m)
    order: list[int] = []
    top = max(degrees)
    while top:
        v = degrees.index(top)
        order.append(v)
        degrees[v] = 0
        top = max(degrees)
    acc: ast.expr = _const(_float(c))
    for v in reversed(order):
        acc = _times_power(acc, names[v], m[v], powers)
    return acc


def _float(c: Fraction | int) -> float:
    """A coefficient as a float constant; one beyond float range is a clear error, not a crash."""
    try:
        return float(c)
    except OverflowError:
        raise RadrvError(f"a coefficient of about 10^{len(str(abs(int(c)))) - 1} is beyond floating point: "
                         "evaluate exactly instead (Artifact.exact)") from None


def _times_power(expr: ast.expr, name: str, k: int, powers: Powers) -> ast.expr:
    """``expr · name^k``, the power a name bound once per call (``_powers_first``)."""
    if k == 0:
        return expr
    power: ast.expr = _name(name)
    if k > 1:
        powers.add((name, k))
        power = _name(f"{name}_{k}")
    if isinstance(expr, ast.Constant) and expr.value == 1.0:
        return power
    return _bin(expr, _MULT, power)


# --- exact helpers ----------------------------------------------------------------------------------


def substitute(terms: Terms, fixed: Mapping[int, Fraction]) -> dict[tuple[int, ...], Fraction]:
    """The polynomial with the variables of ``fixed`` (by index) replaced by their exact values:
    their exponents become 0, and like monomials are collected exactly."""
    out: dict[tuple[int, ...], Fraction] = {}
    for m, c in terms.items():
        coefficient: Fraction = Fraction(c)
        for v, value in fixed.items():
            if m[v]:
                coefficient *= value ** m[v]
        rest = tuple(0 if v in fixed else e for v, e in enumerate(m))
        out[rest] = out.get(rest, Fraction(0)) + coefficient
    return {m: c for m, c in out.items() if c}


def exact_value(terms: Terms, values: Sequence[Fraction | int]) -> Fraction:
    """A polynomial's exact value at a rational (or integer: far faster) point: the terms summed
    over one common denominator, so at an integer point in integers, with no gcd per term."""
    den = math.lcm(*(c.denominator for c in terms.values()))
    total: Fraction | int = 0
    for exps, c in terms.items():
        term: Fraction | int = c.numerator * (den // c.denominator)
        for v, e in zip(values, exps, strict=True):
            if e:
                term *= v**e
        total += term
    return Fraction(total, den) if isinstance(total, int) else total / den


def exact_product(p: Product, factors: Sequence[Terms], values: Sequence[Fraction | int]) -> Fraction:
    """A factored function's exact value (``ZeroDivisionError`` at a pole)."""
    top = p.scale
    for i, e in p.numerator:
        top *= exact_value(factors[i], values) ** e
    bottom = Fraction(1)
    for i, e in p.denominator:
        bottom *= exact_value(factors[i], values) ** e
    return top / bottom
