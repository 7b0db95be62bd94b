"""Compiled artifacts: the closed forms of a model's properties as a versioned data file, and the
runtime object that evaluates them.

The file (JSON via msgspec) holds the model's hash, the parameters with their declared region,
the fixed constants and, per property, numerator and denominator as explicit terms (exponent
vectors and exact rational coefficients written ``"p/q"``), or, compiled in program form, the
straight-line program that computes it (``radrv.param.program``: instructions over registers,
constants exact). Loading parses and validates data; nothing in the file is ever evaluated as
code. Python expressions are stored for people to read.

Runtime API (``from radrv import load_artifact``)::

    a = load_artifact("rad_snag.artifact.json")
    a.parameters                     # ['P2', 'P4', ...]
    a.evaluate({"P2": 0.9, ...})     # {'H1': 0.07, ...}  (name, or text when unnamed)
    a.evaluate_many({"P2": array})   # {'H1': array, ...}  (numpy broadcasting)
    a.gradient(point)                # {'H1': {'P2': -0.3, ...}, ...}
    a.check(point)                   # {'H1': Verdict(value, op, bound, satisfied, margin), ...}
"""

from __future__ import annotations

import functools
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import msgspec

from radrv.errors import RadrvError
from radrv.param.evaluator import (
    Product,
    exact_product,
    exact_value,
    point_function,
    substitute,
)
from radrv.param.program import OPS, Program, run

if TYPE_CHECKING:
    from radrv.param.vectorised import ArrayFunction, Way

FORMAT = "radrv-artifact"
VERSION = 1
SPECIALISED_KEPT = 8  # evaluators specialised to fixed parameter values, kept per artifact
STEP = 1e-20  # the gradient's complex step: far below any parameter's ulp, far above underflow
Fixed = tuple[tuple[int, float], ...]  # (parameter index, value) of parameters fixed over a grid
MAX_EXPONENT = 100_000  # far above any compiled degree; a larger one in a file costs minutes to verify
MAX_INSTRUCTIONS = 500_000  # of one program (ij7's: 23 824); its evaluator takes ~9 s and ~1 GB to build
_RATIONAL = re.compile(r"-?[0-9]+(/0*[1-9][0-9]*)?")  # p or p/q with q != 0
_NONZERO = re.compile(r"-?0*[1-9][0-9]*(/0*[1-9][0-9]*)?")  # the same, p != 0
# characters of one rational in a file (compiled ones have at most 14 here; Python parses at most
# 4300 digits into an int by default)
MAX_DIGITS = 4000
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")  # a PRISM identifier


class Term(msgspec.Struct, array_like=True, forbid_unknown_fields=True):
    exponents: list[int]
    coefficient: str  # exact rational "p" or "p/q"


class FactorRef(msgspec.Struct, array_like=True, forbid_unknown_fields=True):
    index: int  # into ArtifactFile.factors
    exponent: int


class Factored(msgspec.Struct, forbid_unknown_fields=True):
    """The same function as ``scale · Π factors^e / Π factors^e`` (for fast evaluation)."""

    scale: str  # exact rational
    numerator: list[FactorRef]
    denominator: list[FactorRef]


class Instruction(msgspec.Struct, array_like=True, forbid_unknown_fields=True):
    op: str  # "+", "-", "*", "/"
    a: int  # registers: the parameters, then the program's constants, then one per instruction
    b: int


class ProgramSpec(msgspec.Struct, forbid_unknown_fields=True):
    """A property as the straight-line program that computes it (its expanded form is too large)."""

    constants: list[str]  # exact rationals, registers after the parameters
    instructions: list[Instruction]  # each reads earlier registers only
    output: int


class BoundSpec(msgspec.Struct, forbid_unknown_fields=True):
    op: str  # "<", "<=", ">", ">="
    value: str  # exact rational "p/q"


class ParameterSpec(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    low: str | None = None  # the declared region (exact rationals), None when undeclared
    high: str | None = None


class PropertySpec(msgspec.Struct, forbid_unknown_fields=True):
    text: str
    kind: str  # "reachability" | "reward" | "bounded"
    name: str | None = None
    bound: BoundSpec | None = None
    infinite: bool = False  # an expected reward that is infinite (target missed with positive prob.)
    expression: str = ""  # the function in Python syntax, for people; never evaluated
    numerator: list[Term] = msgspec.field(default_factory=list)
    denominator: list[Term] = msgspec.field(default_factory=list)
    factored: Factored | None = None
    program: ProgramSpec | None = None  # program form: no terms, no factored form


class ArtifactFile(msgspec.Struct, forbid_unknown_fields=True):
    format: str
    version: int
    model: str  # the model file's name as given to compile
    model_hash: str  # sha256 of the model text and the constants
    parameters: list[ParameterSpec]
    constants: dict[str, str]
    properties: list[PropertySpec]
    factors: list[list[Term]] = msgspec.field(default_factory=list)  # irreducible, shared
    warnings: list[str] = msgspec.field(default_factory=list)


class Verdict(msgspec.Struct, frozen=True):
    """A property at a point: its value, the bound, whether it holds and by how much (margin > 0
    means satisfied with room to spare; None without a bound)."""

    value: float
    op: str | None
    bound: float | None
    satisfied: bool | None
    margin: float | None


class PropertyInfo(msgspec.Struct, frozen=True):
    key: str  # name, or the text when unnamed: the key of every result dict
    name: str | None
    text: str
    kind: str
    bound: tuple[str, float] | None
    expression: str
    infinite: bool


class Artifact:
    """A loaded artifact: fast scalar and vectorised evaluation, gradients and bound checks."""

    def __init__(self, data: ArtifactFile, source: str = "<artifact>", verify: bool = True) -> None:
        """``verify``: validate the data and check the factored forms against the terms (skipped
        for what compile just produced)."""
        if verify:
            _validate(data, source)
        self.data = data
        self.parameters: list[str] = [p.name for p in data.parameters]
        self.region: dict[str, tuple[float, float]] = {
            p.name: (float(Fraction(p.low)), float(Fraction(p.high)))
            for p in data.parameters
            if p.low is not None and p.high is not None
        }
        self.constants: dict[str, Fraction] = {k: Fraction(v) for k, v in data.constants.items()}
        self.properties: list[PropertyInfo] = [
            PropertyInfo(
                key=p.name or p.text,
                name=p.name,
                text=p.text,
                kind=p.kind,
                bound=(p.bound.op, float(Fraction(p.bound.value))) if p.bound else None,
                expression=p.expression,
                infinite=p.infinite,
            )
            for p in data.properties
        ]
        self._keys = [p.key for p in self.properties]
        self._terms = [(_terms(p.numerator), _terms(p.denominator)) for p in data.properties]
        self._factors = [_terms(f) for f in data.factors]
        self._products = [_product(p.factored) if p.factored else None for p in data.properties]
        self._programs = [_program(p.program, len(self.parameters)) if p.program else None
                          for p in data.properties]
        if verify:
            _check_factored(self, source)
        self._specialised: dict[Fixed, ArrayFunction] = {}

    @functools.cached_property
    def _fast(self) -> Callable[[Mapping[str, Any]], dict[str, Any]]:
        """The compiled evaluator, built on first use (compiling only to save needs none)."""
        return point_function(self._keys, self._products, self._factors, self.parameters, self._programs)

    # --- evaluation -------------------------------------------------------------------------------

    def _missing(self, err: KeyError) -> RadrvError:
        needs = ", ".join(self.parameters)
        return RadrvError(f"missing parameter {err.args[0]!r} (the artifact needs {needs})")

    def evaluate(self, point: Mapping[str, float]) -> dict[str, float]:
        """Every property's value at ``point`` (parameter name -> float; extra keys are ignored).
        At a pole of some property that property is nan (or ±inf), the others are unaffected."""
        try:
            return self._fast(point)
        except KeyError as err:
            raise self._missing(err) from None
        except ZeroDivisionError:
            single = self.evaluate_many({n: [point[n]] for n in self.parameters})
            return {k: float(v[0]) for k, v in single.items()}

    def evaluate_many(self, points: Mapping[str, Any], way: Way | None = None) -> dict[str, Any]:
        """Every property over numpy arrays of parameter values (broadcast against each other),
        by ``radrv.param.vectorised`` (which agrees with ``evaluate`` to rounding, not always bit for
        bit) the given ``way`` or the one estimated faster."""
        import numpy as np

        try:
            arrays = [np.asarray(points[n], dtype=float) for n in self.parameters]
        except KeyError as err:
            raise self._missing(err) from None
        fixed = tuple((i, float(a.reshape(-1)[0])) for i, a in enumerate(arrays)
                      if a.size == 1 and math.isfinite(a.reshape(-1)[0]))
        fn = self._specialise(fixed) if fixed and len(fixed) < len(arrays) else self._arrays
        cols = np.broadcast_arrays(*arrays)
        shape = cols[0].shape if cols else ()
        flat = [c.reshape(-1) for c in cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            out = fn(flat, flat[0].size if flat else 1, way)
        return {key: v.reshape(shape) for key, v in out.items()}

    @functools.cached_property
    def _arrays(self) -> ArrayFunction:
        """The evaluator over arrays, built on first use (around the compiled one)."""
        return self._array_function(self._factors, lambda: self._fast)

    def _array_function(self, factors: list[dict[tuple[int, ...], Fraction]],
                        straight: Callable[[], Callable[[Mapping[str, Any]], dict[str, Any]]]
                        ) -> ArrayFunction:
        from radrv.param.vectorised import ArrayFunction

        return ArrayFunction(self._keys, self._products, factors, self.parameters, straight,
                             any(p is not None for p in self._programs))

    def _specialise(self, fixed: Fixed) -> ArrayFunction:
        """The evaluator over arrays with the parameters that are one value at every point substituted
        exactly (a heatmap varies two of five): far fewer operations, each coefficient rounded once."""
        if not self._factors:  # programs only: nothing to substitute into
            return self._arrays
        fn = self._specialised.get(fixed)
        if fn is None:
            values = {i: Fraction(v) for i, v in fixed}
            factors = [substitute(f, values) for f in self._factors]
            fn = self._array_function(factors, lambda: point_function(self._keys, self._products, factors,
                                                                      self.parameters, self._programs))
            if len(self._specialised) >= SPECIALISED_KEPT:
                self._specialised.pop(next(iter(self._specialised)))
            self._specialised[fixed] = fn
        return fn

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        """Every property's partial derivatives at ``point`` (nan for infinite properties).

        By the complex step (Squire and Trapp, SIAM Review 40, 1998): the closed forms are pure
        arithmetic, so evaluated at ``x + ih`` along one parameter their imaginary part is ``h``
        times the derivative, up to ``O(h^2)`` (nothing at ``h = 1e-20``), with no difference
        taken, hence no cancellation: as accurate as the value itself, from the evaluators every
        update already uses (no second one to build: that took most of a second). The steps are
        the points of one call of the array evaluator the matrix way where that is estimated
        faster (the runtime requirements: a quarter of the time), else each goes through the
        compiled function (few terms, or a program)."""
        try:
            base = [float(point[n]) for n in self.parameters]
        except KeyError as err:
            raise self._missing(err) from None
        n = len(base)
        if n and self._arrays.steps_by_matrices(n):
            stepped = self._steps_by_matrices(base)
        else:
            stepped = [self._step(base, k) for k in range(n)]
        out: dict[str, dict[str, float]] = {key: {} for key in self._keys}
        for name, values in zip(self.parameters, stepped, strict=True):
            for info in self.properties:
                value = complex(values[info.key])
                finite = not info.infinite and math.isfinite(value.real)
                out[info.key][name] = value.imag / STEP if finite else math.nan
        return out

    def _steps_by_matrices(self, base: list[float]) -> list[dict[str, Any]]:
        """Every property at each parameter's complex step, step k the k-th of the points."""
        import numpy as np

        n = len(base)
        columns = [np.full(n, v, dtype=complex) for v in base]
        for k, column in enumerate(columns):
            column[k] = complex(base[k], STEP)
        with np.errstate(divide="ignore", invalid="ignore"):
            arrays = self._arrays(columns, n, "matrices")
        return [{key: values[k] for key, values in arrays.items()} for k in range(n)]

    def _step(self, base: list[float], k: int) -> dict[str, Any]:
        """Every property at the complex step of parameter ``k``, by the compiled function."""
        shifted = {name: complex(v, STEP if i == k else 0.0) for i, (name, v) in
                   enumerate(zip(self.parameters, base, strict=True))}
        try:
            return self._fast(shifted)
        except ZeroDivisionError:  # a pole of some property: the others are unaffected
            import numpy as np

            with np.errstate(divide="ignore", invalid="ignore"):
                arrays = self._fast({name: np.array([v]) for name, v in shifted.items()})
            return {key: np.asarray(v).reshape(-1)[0] for key, v in arrays.items()}

    def check(self, point: Mapping[str, float]) -> dict[str, Verdict]:
        """Every property's value against its bound (properties without a bound: satisfied None)."""
        values = self.evaluate(point)
        out = {}
        for p in self.properties:
            value = values[p.key]
            if p.bound is None:
                out[p.key] = Verdict(value, None, None, None, None)
                continue
            op, bound = p.bound
            margin = bound - value if op in ("<", "<=") else value - bound
            ok = margin > 0 or (margin == 0 and op in ("<=", ">="))
            out[p.key] = Verdict(value, op, bound, bool(ok) and not math.isnan(value), margin)
        return out

    # --- exact access -------------------------------------------------------------------------------

    def function(self, key: str) -> Any:
        """The exact ``RatFunc`` of a property (imports FLINT; for tests, tools, presentation)."""
        from radrv.param.ratfunc import Ring

        i = self._keys.index(key)
        if self._programs[i] is not None:
            raise RadrvError(f"{key} was compiled in program form: it has no expanded rational function "
                             "(evaluate it, or take its exact value at a point with exact())")
        ring = Ring(self.parameters)
        num, den = self._terms[i]
        return ring.from_terms(num, den)

    def exact(self, point: Mapping[str, Fraction]) -> dict[str, Fraction | float]:
        """Every property's exact value at a rational point (reference for the float paths)."""
        try:
            values = [Fraction(point[n]) for n in self.parameters]
        except KeyError as err:
            raise self._missing(err) from None
        out: dict[str, Fraction | float] = {}
        for i, key in enumerate(self._keys):
            if self.data.properties[i].infinite:
                out[key] = math.inf
                continue
            program = self._programs[i]
            if program is not None:
                out[key] = run(program, values)
                continue
            num, den = self._terms[i]
            out[key] = exact_value(num, values) / exact_value(den, values)
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        with open(path, "wb") as f:
            f.write(msgspec.json.format(msgspec.json.encode(self.data), indent=1))


def load_artifact(path: str | os.PathLike[str], verify: bool = True) -> Artifact:
    """Read and validate an artifact file (one clear error naming the file and field if broken);
    ``verify`` False: the data's consistency is not checked again (a file this process, or its
    parent, has just loaded with it)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as err:
        raise RadrvError(f"cannot read artifact {path}: {err.strerror}") from None
    try:
        data = msgspec.json.decode(raw, type=ArtifactFile)
    except msgspec.ValidationError as err:
        raise RadrvError(f"{path}: not a valid radrv artifact: {err}") from None
    except msgspec.DecodeError as err:
        raise RadrvError(f"{path}: not a JSON artifact: {err}") from None
    return Artifact(data, str(path), verify)


def _validate(data: ArtifactFile, source: str) -> None:
    if data.format != FORMAT:
        raise RadrvError(f"{source}: format is {data.format!r}, expected {FORMAT!r}")
    if data.version != VERSION:
        raise RadrvError(f"{source}: artifact version {data.version} is not supported (expected {VERSION})")
    n = len(data.parameters)
    for key, value in data.constants.items():
        _rational(value, f"{source}: constants.{key}")
    seen: set[str] = set()
    for i, p in enumerate(data.parameters):
        if not _NAME.fullmatch(p.name) or p.name in seen:
            what = "given twice" if p.name in seen else "not a parameter name (a PRISM identifier)"
            raise RadrvError(f"{source}: parameters[{i}].name: {p.name!r} is {what}")
        seen.add(p.name)
        for field in ("low", "high"):
            if getattr(p, field) is not None:
                _rational(getattr(p, field), f"{source}: parameters.{p.name}.{field}", as_float=True)
        if p.low is not None and p.high is not None and Fraction(p.low) > Fraction(p.high):
            raise RadrvError(f"{source}: parameters.{p.name}: empty region {p.low}:{p.high}")
    for i, factor in enumerate(data.factors):
        _check_terms(factor, n, f"{source}: factors[{i}]")
    for i, prop in enumerate(data.properties):
        where = f"{source}: properties[{i}]"
        if prop.kind not in ("reachability", "reward", "bounded"):
            raise RadrvError(f"{where}.kind: unknown kind {prop.kind!r}")
        if prop.bound is not None:
            if prop.bound.op not in ("<", "<=", ">", ">="):
                raise RadrvError(f"{where}.bound.op: unknown comparison {prop.bound.op!r}")
            _rational(prop.bound.value, f"{where}.bound.value", as_float=True)
        if prop.infinite:
            if prop.program is not None or prop.numerator or prop.denominator or prop.factored is not None:
                raise RadrvError(f"{where}: infinite, and yet a function (an infinite value has none)")
            continue
        if prop.program is not None:
            if prop.numerator or prop.denominator or prop.factored is not None:
                raise RadrvError(f"{where}: a program and terms both (a property is one or the other)")
            _check_program(prop.program, n, f"{where}.program")
            continue
        if not prop.denominator:
            raise RadrvError(f"{where}.denominator: empty (a denominator is never zero)")
        if prop.factored is None:
            raise RadrvError(f"{where}.factored: missing")
        _rational(prop.factored.scale, f"{where}.factored.scale")
        for part in ("numerator", "denominator"):
            for j, ref in enumerate(getattr(prop.factored, part)):
                if not 0 <= ref.index < len(data.factors) or not 1 <= ref.exponent <= MAX_EXPONENT:
                    raise RadrvError(f"{where}.factored.{part}[{j}]: no factor {ref.index} (or exponent < 1)")
        for part in ("numerator", "denominator"):
            _check_terms(getattr(prop, part), n, f"{where}.{part}")


def _check_terms(terms: Sequence[Term], n: int, where: str) -> None:
    """Each term: ``n`` exponents in [0, MAX_EXPONENT] and a non-zero exact rational coefficient
    (checked on its text: thousands of them, each made a Fraction again by ``_terms``). All at
    once first (C-level passes over the lot, a third of the time); term by term, for the message,
    only if something is wrong."""
    texts = [t.coefficient for t in terms]
    rows = [t.exponents for t in terms]
    every = [e for row in rows for e in row]
    if (all(len(row) == n for row in rows) and min(every, default=0) >= 0
            and max(every, default=0) <= MAX_EXPONENT and max(map(len, texts), default=0) <= MAX_DIGITS
            and all(map(_NONZERO.fullmatch, texts))):
        return
    for j, term in enumerate(terms):
        exponents, text = term.exponents, term.coefficient
        if len(exponents) != n or min(exponents, default=0) < 0 or max(exponents, default=0) > MAX_EXPONENT:
            raise RadrvError(f"{where}[{j}]: needs {n} non-negative exponents, at most {MAX_EXPONENT}")
        if len(text) > MAX_DIGITS or not _RATIONAL.fullmatch(text):
            _rational(text, f"{where}[{j}]")  # says which
        if not text.lstrip("-").partition("/")[0].strip("0"):
            raise RadrvError(f"{where}[{j}]: coefficient 0 (a compiled polynomial has no zero terms; "
                             "a denominator of them would be zero)")


def _check_program(program: ProgramSpec, n: int, where: str) -> None:
    """Known operations, each on registers before its own; constants exact; the output a register."""
    if len(program.instructions) > MAX_INSTRUCTIONS:
        raise RadrvError(f"{where}.instructions: {len(program.instructions)} (at most {MAX_INSTRUCTIONS})")
    for j, c in enumerate(program.constants):
        _rational(c, f"{where}.constants[{j}]", as_float=True)
    first = n + len(program.constants)
    for k, ins in enumerate(program.instructions):
        if ins.op not in OPS or len(ins.op) != 1:
            raise RadrvError(f"{where}.instructions[{k}].op: {ins.op[:10]!r} is not one of + - * /")
        if not (0 <= ins.a < first + k and 0 <= ins.b < first + k):
            raise RadrvError(f"{where}.instructions[{k}]: reads a register not yet computed")
    if not 0 <= program.output < first + len(program.instructions):
        raise RadrvError(f"{where}.output: no register {program.output}")


def _program(spec: ProgramSpec, n: int) -> Program:
    return Program(n, tuple(Fraction(c) for c in spec.constants),
                   tuple((i.op, i.a, i.b) for i in spec.instructions), spec.output)


def encode_program(program: Program) -> ProgramSpec:
    return ProgramSpec([rational_text(c) for c in program.constants],
                       [Instruction(op, a, b) for op, a, b in program.instructions], program.output)


def _rational(text: str, where: str, as_float: bool = False) -> Fraction:
    """``text`` as an exact rational; ``as_float``: it is also used as a float (regions, bounds)."""
    if len(text) > MAX_DIGITS:
        raise RadrvError(f"{where}: a number of {len(text)} characters (at most {MAX_DIGITS})")
    if not _RATIONAL.fullmatch(text):
        raise RadrvError(f"{where}: {text[:40]!r} is not an exact rational p or p/q")
    value = Fraction(text)
    if as_float:
        try:
            float(value)
        except OverflowError:
            raise RadrvError(f"{where}: {text[:20]}... is beyond floating point") from None
    return value


def _product(f: Factored) -> Product:
    return Product(
        Fraction(f.scale),
        tuple((r.index, r.exponent) for r in f.numerator),
        tuple((r.index, r.exponent) for r in f.denominator),
    )


def _check_factored(a: Artifact, source: str) -> None:
    """The factored form must be the same function as the explicit terms: compared exactly at the
    first of a few integer points that is a pole of neither (a corrupted or hand-edited file is
    refused, not mis-evaluated)."""
    n = len(a.parameters)
    for i, product in enumerate(a._products):
        if product is None:
            continue
        num, den = a._terms[i]
        for k in range(2, 6):
            values = [k + j for j in range(n)]  # integer points: exact and cheap
            try:
                expected = exact_value(num, values) / exact_value(den, values)
                got = exact_product(product, a._factors, values)
            except ZeroDivisionError:
                continue
            if got != expected:
                raise RadrvError(f"{source}: properties[{i}].factored is not the function its terms give")
            break


def _terms(terms: Sequence[Term]) -> dict[tuple[int, ...], Fraction]:
    return {tuple(t.exponents): _coefficient(t.coefficient) for t in terms}


def _coefficient(text: str) -> Fraction:
    """A validated "p" or "p/q" (ints stay ints: faster exact arithmetic, same values)."""
    if "/" not in text:
        return int(text)  # type: ignore[return-value]
    p, q = text.split("/")
    return Fraction(int(p), int(q))


def encode_terms(terms: Mapping[tuple[int, ...], Fraction]) -> list[Term]:
    """Terms for the file, in a fixed order (descending degree, then exponents)."""
    ordered = sorted(terms.items(), key=lambda kv: (-sum(kv[0]), tuple(-e for e in kv[0])))
    return [Term(list(m), rational_text(c)) for m, c in ordered]


def rational_text(c: Fraction) -> str:
    """An exact rational as the artifact writes it (``"p"`` or ``"p/q"``)."""
    return str(c.numerator) if c.denominator == 1 else f"{c.numerator}/{c.denominator}"
