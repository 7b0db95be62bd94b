"""Exact multivariate rational functions over FLINT polynomials, kept in canonical form.

A ``Ring`` fixes the parameter names (one FLINT context shared by every function over them);
a ``RatFunc`` is a numerator/denominator pair that is always reduced: coprime, and normalised so
that equal functions have identical representations (so ``==`` is structural and two correct
engines print the same thing). Arithmetic follows Henrici's gcd-sparing formulas (Knuth TAOCP 2,
4.5.1), which keep results reduced while only taking gcds of the smaller cofactors.

Two coefficient kinds are supported (``bench/compile.py`` measures both): ``"fmpz"`` stores
integer polynomials with the denominator's leading coefficient positive and no common integer
content; ``"fmpq"`` stores rational polynomials with a monic denominator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from fractions import Fraction
from typing import Any

import flint

from radrv.param.evaluator import exact_value

Scalar = int | Fraction


class Ring:
    """The parameter set of a family of rational functions (term order: degree, then lex)."""

    def __init__(self, names: Sequence[str], kind: str = "fmpz") -> None:
        if kind not in ("fmpz", "fmpq"):
            raise ValueError(f"unknown coefficient kind {kind!r}")
        self.names = tuple(names)
        self.kind = kind
        context = flint.fmpz_mpoly_ctx if kind == "fmpz" else flint.fmpq_mpoly_ctx
        self.ctx: Any = context.get(self.names, "deglex")
        self._one = self.ctx.constant(1)
        self._consts: dict[Scalar, RatFunc] = {}
        self.zero = RatFunc(self, self.ctx.constant(0), self._one)
        self.one = RatFunc(self, self._one, self._one)

    def __repr__(self) -> str:
        return f"Ring({list(self.names)!r}, kind={self.kind!r})"

    def gen(self, name: str) -> RatFunc:
        """The parameter ``name`` as a function."""
        return RatFunc(self, self.ctx.gen(self.names.index(name)), self._one)

    def gens(self) -> dict[str, RatFunc]:
        return {name: self.gen(name) for name in self.names}

    def const(self, value: Scalar) -> RatFunc:
        """An exact constant (``bool`` and ``int`` and ``Fraction`` accepted); cached, since chains
        repeat the same few probabilities and functions are immutable."""
        known = self._consts.get(value)
        if known is not None:
            return known
        q = Fraction(value)
        if self.kind == "fmpq":
            made = RatFunc(self, self.ctx.constant(flint.fmpq(q.numerator, q.denominator)), self._one)
        else:
            made = RatFunc(self, self.ctx.constant(q.numerator), self.ctx.constant(q.denominator))
        self._consts[value] = made
        return made

    def coerce(self, value: RatFunc | Scalar) -> RatFunc:
        """Any value the builder may produce (a parameter expression or a plain number)."""
        if isinstance(value, RatFunc):
            if value.ring.ctx is not self.ctx:
                raise ValueError("rational functions over different parameter sets")
            return value
        return self.const(value)

    def from_terms(
        self, numerator: Mapping[tuple[int, ...], Fraction], denominator: Mapping[tuple[int, ...], Fraction]
    ) -> RatFunc:
        """A function from explicit terms (exponent vector -> coefficient), reduced on the way in."""
        return self.polynomial(numerator) / self.polynomial(denominator)

    def polynomial(self, terms: Mapping[tuple[int, ...], Fraction]) -> RatFunc:
        """A polynomial from explicit terms (over fmpz: scaled to integer coefficients by their
        common denominator, then divided by it, which normalises)."""
        coeffs = {e: Fraction(c) for e, c in terms.items()}
        if self.kind == "fmpq":
            exact = {e: flint.fmpq(c.numerator, c.denominator) for e, c in coeffs.items()}
            return RatFunc(self, self.ctx.from_dict(exact), self._one)
        lcm = math.lcm(*(c.denominator for c in coeffs.values()))
        scaled = {e: int(c * lcm) for e, c in coeffs.items()}
        return RatFunc(self, self.ctx.from_dict(scaled), self._one) / lcm


def _fraction(c: Any) -> Fraction:
    """A FLINT integer or rational coefficient as a Python ``Fraction``."""
    if isinstance(c, flint.fmpq):
        return Fraction(int(c.p), int(c.q))
    return Fraction(int(c))


class RatFunc:
    """``num / den`` in canonical form; immutable; supports + - * / with ints and Fractions."""

    __slots__ = ("_hash", "den", "num", "ring")

    def __init__(self, ring: Ring, num: Any, den: Any) -> None:
        """Trusts that ``num``/``den`` is already canonical; use ``Ring`` methods or arithmetic."""
        self.ring = ring
        self.num = num
        self.den = den
        self._hash: int | None = None

    # --- construction helpers -----------------------------------------------------------------

    def _make(self, num: Any, den: Any) -> RatFunc:
        """Normalise a coprime pair: sign (fmpz) or monic denominator (fmpq)."""
        if num.is_zero():
            return self.ring.zero
        lead = den.leading_coefficient()
        if self.ring.kind == "fmpq":
            if lead != 1:
                num, den = num / lead, den / lead
        elif lead < 0:
            num, den = -num, -den
        return RatFunc(self.ring, num, den)

    def _other(self, other: object) -> RatFunc | None:
        if isinstance(other, RatFunc):
            if other.ring.ctx is not self.ring.ctx:
                raise ValueError("rational functions over different parameter sets")
            return other
        if isinstance(other, (int, Fraction)):
            return self.ring.const(other)
        return None

    # --- arithmetic -----------------------------------------------------------------------------

    def __add__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return self._add(o.num, o.den)

    __radd__ = __add__

    def __sub__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return self._add(-o.num, o.den)

    def __rsub__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return o - self

    def _add(self, c: Any, d: Any) -> RatFunc:
        a, b = self.num, self.den
        if c.is_zero():
            return self
        if a.is_zero():
            return self._make(c, d)
        if b == d:
            n = a + c
            if b.is_one():
                return self._make(n, b)
            g = n.gcd(b)
            return self._make(n / g, b / g) if not g.is_one() else self._make(n, b)
        if b.is_one():
            return self._make(a * d + c, d)
        if d.is_one():
            return self._make(a + c * b, b)
        g = b.gcd(d)
        if g.is_one():
            return self._make(a * d + c * b, b * d)
        b1, d1 = b / g, d / g
        n = a * d1 + c * b1
        g2 = n.gcd(g)
        if g2.is_one():
            return self._make(n, b1 * d)
        return self._make(n / g2, b1 * (d / g2))

    def __mul__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return self._mul(o.num, o.den)

    __rmul__ = __mul__

    def _mul(self, c: Any, d: Any) -> RatFunc:
        a, b = self.num, self.den
        if a.is_zero() or c.is_zero():
            return self.ring.zero
        g1 = a.gcd(d) if not d.is_one() else d
        g2 = c.gcd(b) if not b.is_one() else b
        if not g1.is_one():
            a, d = a / g1, d / g1
        if not g2.is_one():
            c, b = c / g2, b / g2
        return self._make(a * c, b * d)

    def __truediv__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        if o.num.is_zero():
            raise ZeroDivisionError("division by the zero function")
        return self._mul(o.den, o.num)

    def __rtruediv__(self, other: object) -> RatFunc:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return o / self

    def __neg__(self) -> RatFunc:
        return RatFunc(self.ring, -self.num, self.den)

    def __pos__(self) -> RatFunc:
        return self

    def __pow__(self, k: int) -> RatFunc:
        if not isinstance(k, int):
            return NotImplemented
        if k < 0:
            return self.ring.one / (self**-k)
        return RatFunc(self.ring, self.num**k, self.den**k)

    # --- comparison and inspection --------------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        o = self._other(other)
        if o is None:
            return NotImplemented
        return bool(self.num == o.num and self.den == o.den)

    def __hash__(self) -> int:
        """Cached: lumping hashes the same transition probabilities round after round."""
        if self._hash is None:
            self._hash = hash((str(self.num), str(self.den)))
        return self._hash

    def __bool__(self) -> bool:
        return not self.num.is_zero()

    def is_zero(self) -> bool:
        return bool(self.num.is_zero())

    def is_constant(self) -> bool:
        return bool(self.num.is_constant() and self.den.is_constant())

    def constant_value(self) -> Fraction:
        """The value of a constant function (``ValueError`` if it depends on a parameter)."""
        if not self.is_constant():
            raise ValueError(f"{self} is not a constant")
        return _const_of(self.num) / _const_of(self.den)

    def numerator_terms(self) -> dict[tuple[int, ...], Fraction]:
        """Explicit terms of the numerator (exponent vector -> exact coefficient)."""
        return _poly_terms(self.num)

    def denominator_terms(self) -> dict[tuple[int, ...], Fraction]:
        return _poly_terms(self.den)

    def factorization(self) -> tuple[Fraction, list[tuple[dict[tuple[int, ...], Fraction], int]], list[Any]]:
        """``(scale, numerator factors, denominator factors)``: irreducible, primitive factors with
        positive leading coefficient (FLINT's canonical choice), each as (terms, exponent)."""
        if self.is_zero():
            return Fraction(0), [], []
        cn, top = self.num.factor()
        cd, bottom = self.den.factor()

        def listed(fs: Any) -> list[tuple[dict[tuple[int, ...], Fraction], int]]:
            return [(_poly_terms(f), int(e)) for f, e in fs]

        return _fraction(cn) / _fraction(cd), listed(top), listed(bottom)

    def evaluate(self, point: Mapping[str, Scalar]) -> Fraction:
        """Exact value at a rational point (``ZeroDivisionError`` on a pole)."""
        values = [Fraction(point[n]) for n in self.ring.names]
        num = exact_value(self.numerator_terms(), values)
        den = exact_value(self.denominator_terms(), values)
        return num / den

    def derivative(self, name: str) -> RatFunc:
        """The partial derivative (quotient rule), reduced."""
        i = self.ring.names.index(name)
        n, d = self.num, self.den
        top = RatFunc(self.ring, n.derivative(i) * d - n * d.derivative(i), self.ring._one)
        return top / RatFunc(self.ring, d * d, self.ring._one)

    def python(self) -> str:
        """The function in Python syntax (``**`` for powers) over the parameter names."""
        num = _python_poly(self.numerator_terms(), self.ring.names)
        if self.den.is_one():
            return num
        return f"({num})/({_python_poly(self.denominator_terms(), self.ring.names)})"

    def __str__(self) -> str:
        return self.python()

    def __repr__(self) -> str:
        return f"RatFunc({self.python()})"


def _poly_terms(poly: Any) -> dict[tuple[int, ...], Fraction]:
    return {tuple(int(e) for e in m): _fraction(c) for m, c in poly.terms()}


def _const_of(poly: Any) -> Fraction:
    return _fraction(poly.leading_coefficient()) if not poly.is_zero() else Fraction(0)


def _python_poly(terms: Mapping[tuple[int, ...], Fraction], names: Sequence[str]) -> str:
    """Terms in descending order as ``c*x**2*y + ...``; integers when the coefficient is one."""
    if not terms:
        return "0"
    parts: list[str] = []
    ordered = sorted(terms.items(), key=lambda kv: (-sum(kv[0]), tuple(-e for e in kv[0])))
    for exps, c in ordered:
        factors = [n if e == 1 else f"{n}**{e}" for n, e in zip(names, exps, strict=True) if e]
        mag = abs(c)
        coeff = str(mag.numerator) if mag.denominator == 1 else f"{mag.numerator}/{mag.denominator}"
        if factors and mag == 1:
            body = "*".join(factors)
        elif factors and mag.denominator == 1:
            body = "*".join([coeff, *factors])
        elif factors:
            body = f"({coeff})*" + "*".join(factors)
        else:
            body = coeff
        sign = "-" if c < 0 else "+"
        parts.append(("-" if sign == "-" else "") + body if not parts else f" {sign} {body}")
    return "".join(parts)
