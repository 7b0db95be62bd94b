"""The closed forms over arrays of points: Horner's scheme, or polynomials as matrix products.

Horner's scheme over numpy arrays (the straight-line function of ``radrv.param.evaluator`` given
arrays) is one array operation per term or more (the paper model's runtime requirements: 3 750 for
1 091 terms), each paying numpy's call overhead, about a microsecond, besides its pass over the
points: at the 2 000 posterior draws of a confidence, three quarters of the time. The other way
splits the variables in two groups and makes each polynomial the bilinear form
``p(x) = Σ_{u,v} C[u, v] · s_u(x) · t_v(x)`` of its monomials over the left group (``s_u``) and
over the right one (``t_v``): every distinct monomial of a group is one array product (an earlier
monomial times one variable), shared by all the polynomials, and the sum is one matrix product
per polynomial, which BLAS does at many operations a cycle. The split is chosen greedily on an
estimate of the time, and each call takes the way estimated faster for its number of points
(the matrices win on many terms over few points; Horner on few terms, or over many points).

Each coefficient is rounded once either way; the rounding error of both is bounded by a small
multiple of the unit roundoff times the sum of the terms' magnitudes (Higham, *Accuracy and
Stability of Numerical Algorithms*, 2002, §3.1 and §5.1), and the tests hold both to 1e-12
relative against exact values. They are not bit for bit the same.
"""

from __future__ import annotations

import dis
import functools
import threading
import types
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

from radrv.param.evaluator import Product, Terms, _float

Exponents = tuple[int, ...]
Way = Literal["matrices", "horner"]
PointFunction = Callable[[Mapping[str, Any]], dict[str, Any]]
WORKING_SET = 1 << 22  # bytes of the matrix way's working arrays for a block (a confidence's draws: one)
CHUNK = 1 << 16  # points per block of the straight-line function, so its temporaries stay in cache

# Time per point in ns, fitted on the development machine (2 000 and 200 points, 120 splits of the
# runtime requirements' factors, 8 % median error; Horner at 2 000 and 32 768 points): per array
# pass of the straight-line function and per call of it; per monomial row built and per call of
# it; per row gathered, per output row, per multiply-add of a matrix product, per polynomial's calls.
_OP, _OP_CALL = 0.31, 1373.0
_ROW, _ROW_CALL, _GATHER, _OUT, _MAC, _POLY_CALLS = 0.41, 880.0, 1.4, 0.9, 0.017, 6900.0
_NOMINAL = 2048  # points a split is chosen for
# ns a point below which Horner's scheme is not compared with the matrices (a split costs
# milliseconds to choose; measured, the matrices won only above ~300 ns a point)
_FLOOR = 200.0
# ns per operation of the straight-line function on Python complex numbers (a gradient's steps one
# at a time; measured 32-52), and the ns of all the steps below which they are not compared
_STEP_OP, _STEP_FLOOR = 45.0, 100_000.0


class ArrayFunction:
    """Every property over 1-D arrays of points (one per parameter, equal lengths)."""

    def __init__(self, keys: Sequence[str], products: Sequence[Product | None], factors: Sequence[Terms],
                 names: Sequence[str], straight: Callable[[], PointFunction], programmed: bool) -> None:
        """``products``: each property's product of ``factors`` (None: infinite); ``straight`` makes
        the straight-line function of the same properties (when first needed: by Horner's scheme,
        or to count its operations where their lower bound does not decide an estimate), which
        alone evaluates them when some are ``programmed`` (``radrv.param.program``)."""
        self._make_straight, self._names = straight, tuple(names)
        self._keys, self._products = tuple(keys), tuple(products)
        used = sorted({i for p in products if p for i, _ in (*p.numerator, *p.denominator)})
        self._slot = {factor: k for k, factor in enumerate(used)}
        self._polys = [factors[i] for i in used]
        self._additions = sum(max(len(p) - 1, 0) for p in self._polys)  # at least that many operations
        self._programmed = programmed
        self._plan: Split | None = None  # chosen when first needed
        self._bilinear: Bilinear | None = None

    @functools.cached_property
    def _straight(self) -> PointFunction:
        return self._make_straight()

    @functools.cached_property
    def _operations(self) -> int:
        return operations(self._straight)

    def _costs_over(self, value: float, cost: Callable[[float], float]) -> bool:
        """Whether ``cost`` (increasing in a number of operations) of the straight-line function's
        operations exceeds ``value``: from their lower bound, the additions, when that says so, else
        from their count (the function compiled: tens of milliseconds for thousands of terms)."""
        return cost(self._additions) > value or cost(self._operations) > value

    def way(self, size: int) -> Way:
        """How ``size`` points are evaluated: the way estimated faster."""
        horner = functools.partial(_straight_per_point, size=size)
        if self._programmed or not self._costs_over(_FLOOR, horner):
            return "horner"
        return "matrices" if self._costs_over(self._split().per_point(size), horner) else "horner"

    def steps_by_matrices(self, size: int) -> bool:
        """Whether ``size`` complex steps (``Artifact.gradient``) are estimated faster as the points
        of one call the matrix way than each through the straight-line function on Python numbers."""
        one_by_one = _STEP_OP.__mul__
        if self._programmed or not self._costs_over(_STEP_FLOOR / size, one_by_one):
            return False
        return self._costs_over(self._split().per_point(size), one_by_one)

    def _split(self) -> Split:
        if self._plan is None:
            self._plan = Split.of(self._polys, len(self._names))
        return self._plan

    def __call__(self, columns: Sequence[np.ndarray], size: int, way: Way | None = None
                 ) -> dict[str, np.ndarray]:
        """Every property at the ``size`` points, blockwise, the given ``way`` or the faster (real
        points, or complex ones: ``Artifact.gradient``'s complex steps)."""
        way = way or self.way(size)
        if way == "matrices":
            if self._programmed:
                raise ValueError("properties in program form are evaluated by Horner's scheme only")
            if self._bilinear is None:
                self._bilinear = Bilinear(self._polys, self._split(), len(self._names))
            block, fn = self._bilinear.block, self._by_matrices
        else:
            block, fn = CHUNK, self._by_horner
        dtype = np.result_type(float, *columns)
        out = {key: np.empty(size, dtype) for key in self._keys}
        for lo in range(0, size, block):
            values = fn([_dense(c[lo : lo + block]) for c in columns], min(block, size - lo))
            for key, value in values.items():
                out[key][lo : lo + block] = value
        return out

    def _by_horner(self, columns: list[np.ndarray], _size: int) -> dict[str, Any]:
        return self._straight(dict(zip(self._names, columns, strict=True)))

    def _by_matrices(self, columns: list[np.ndarray], size: int) -> dict[str, Any]:
        assert self._bilinear is not None
        values = self._bilinear(columns, size)
        out: dict[str, Any] = {}
        for key, p in zip(self._keys, self._products, strict=True):
            if p is None:
                out[key] = np.inf
                continue
            top = np.full(size, _float(p.scale), values[0].dtype if values else float)
            for i, e in p.numerator:
                top *= values[self._slot[i]] if e == 1 else values[self._slot[i]] ** e
            for i, e in p.denominator:
                top /= values[self._slot[i]] if e == 1 else values[self._slot[i]] ** e
            out[key] = top
        return out


def _dense(column: np.ndarray) -> np.ndarray:
    """A strided column (a posterior draw's, a column of a matrix of them) copied contiguous: the
    arithmetic over it is a third slower. One value repeated (stride 0) is left as it is."""
    return column if column.strides[0] in (0, column.itemsize) else np.ascontiguousarray(column)


def operations(fn: Callable[..., Any]) -> int:
    """The arithmetic operations a straight-line function does (its ``BINARY_OP`` instructions:
    each a pass over the points when given arrays)."""
    code: types.CodeType = fn.__code__
    return sum(1 for op in code.co_code[::2] if op == _BINARY_OP)


_BINARY_OP = dis.opmap["BINARY_OP"]


def _straight_per_point(operations: float, size: int) -> float:
    return operations * (_OP + _OP_CALL / min(size, CHUNK))


class Split:
    """Which variables make the left group, and what the estimate needs of it."""

    def __init__(self, left: tuple[int, ...], nvars: int, rows: int, per_point: float, calls: float) -> None:
        self.left, self.right = left, tuple(v for v in range(nvars) if v not in left)
        self.rows = rows  # monomials over either group (without those only needed to build others)
        self._work, self._calls = per_point, calls  # ns per point, and ns per block of calls
        self.block = max(256, WORKING_SET // (8 * max(rows, 1)))  # the estimate's; Bilinear's counts more

    def per_point(self, size: int) -> float:
        return self._work + self._calls / min(size, self.block)

    @classmethod
    def of(cls, polys: Sequence[Terms], nvars: int) -> Split:
        """From no variable on the left, one moved to the other group while that lowers the
        estimate at ``_NOMINAL`` points most."""
        counts = _Counts(polys, nvars)
        left: frozenset[int] = frozenset()
        keys = counts.total * 0  # each monomial's key over the left group
        best = counts.estimate(left, keys)
        while True:
            moves = [(left ^ {v}, keys - counts.columns[v] if v in left else keys + counts.columns[v])
                     for v in range(nvars)]
            found, moved = min(((counts.estimate(*move), move) for move in moves),
                               key=lambda pair: pair[0].per_point(_NOMINAL), default=(best, (left, keys)))
            if found.per_point(_NOMINAL) >= best.per_point(_NOMINAL):
                return best
            best, (left, keys) = found, moved


class _Counts:
    """Distinct monomials over a group of variables, per polynomial and over all of them, counted
    with numpy: a monomial's key over a group is the sum of its columns hashed (salted, wrapping),
    cut to the bits left beside its polynomial's index (a collision, about 2^-40 a pair, would only
    misjudge an estimate)."""

    def __init__(self, polys: Sequence[Terms], nvars: int) -> None:
        self.nvars, self.polys = nvars, len(polys)
        exponents = [np.array(list(p), dtype=np.int64).reshape(len(p), nvars) for p in polys]
        every = np.concatenate(exponents) if exponents else np.zeros((0, nvars), dtype=np.int64)
        salt = np.random.default_rng(nvars).integers(1, 1 << 62, size=nvars, dtype=np.int64)
        self.columns = list((every * salt).T)
        self.total = np.sum(self.columns, axis=0, dtype=np.int64) if nvars else np.zeros(len(every), np.int64)
        self.bits = 62 - self.polys.bit_length()
        owner = np.repeat(np.arange(self.polys, dtype=np.int64), [len(e) for e in exponents])
        self.owners = owner << self.bits

    def estimate(self, left: frozenset[int], keys: np.ndarray) -> Split:
        """The split with ``left`` on the left, ``keys`` the monomials' keys over it."""
        counts, unions = [], []
        for side in (keys, self.total - keys):
            side = side & ((1 << self.bits) - 1)
            unions.append(int(_starts(np.sort(side)).sum()))
            pairs = np.sort(side | self.owners)  # by polynomial, then key
            counts.append(np.bincount(pairs[_starts(pairs)] >> self.bits, minlength=self.polys))
        s, t = counts
        padded = 2 * s > unions[0]  # as ``Bilinear`` does: all the left rows, zeros for the others
        s = np.where(padded, unions[0], s)
        gathered = np.where(padded, 0, s) + np.where(t < unions[1], t, 0)
        rows = sum(unions)
        work = _ROW * rows + _GATHER * gathered.sum() + _OUT * t.sum() + _MAC * (s * t).sum()
        return Split(tuple(sorted(left)), self.nvars, rows, float(work),
                     _ROW_CALL * rows + _POLY_CALLS * self.polys)


def _starts(ordered: np.ndarray) -> np.ndarray:
    """Where a sorted array's values begin."""
    first = np.ones(len(ordered), dtype=bool)
    first[1:] = ordered[1:] != ordered[:-1]
    return first


class Bilinear:
    """The polynomials' values over blocks of points, by the split's matrix products.

    Its working arrays (a block's monomial rows, gathered rows, products) are kept from call to
    call: fresh, arrays that size come from the kernel page by page, each page faulted in, which
    cost as much again as the arithmetic (and varied from process to process). A call while
    another holds them (another thread) makes its own."""

    def __init__(self, polys: Sequence[Terms], split: Split, nvars: int) -> None:
        terms = sum(map(len, polys))
        exponents = np.array([m for p in polys for m in p], dtype=np.int64).reshape(terms, nvars)
        coefficients = np.array([_float(c) for p in polys for c in p.values()])
        self._left, rows = _Monomials.of(exponents[:, list(split.left)], split.left)
        self._right, cols = _Monomials.of(exponents[:, list(split.right)], split.right)
        nleft, nright = len(self._left.steps) + 1, len(self._right.steps) + 1
        self._forms: list[tuple[np.ndarray | None, np.ndarray | None, np.ndarray]] = []
        lo = 0
        for poly in polys:
            hi = lo + len(poly)
            used_rows, at_row = np.unique(rows[lo:hi], return_inverse=True)
            used_cols, at_col = np.unique(cols[lo:hi], return_inverse=True)
            if 2 * len(used_rows) > nleft:  # most of the rows: zeros for the others, no gather
                used_rows, at_row = np.arange(nleft), used_rows[at_row]
            matrix = np.zeros((len(used_cols), len(used_rows)))  # transposed: it multiplies the rows
            matrix[at_col, at_row] = coefficients[lo:hi]  # a polynomial's monomials are distinct
            self._forms.append((_gather(used_rows, nleft), _gather(used_cols, nright), matrix))
            lo = hi
        gathered = max((len(r) for r, _, _ in self._forms if r is not None), default=0)
        gathered = max([gathered, *(len(c) for _, c, _ in self._forms if c is not None)])
        products = max((m.shape[0] for _, _, m in self._forms), default=0)
        self._shape = (nleft, nright, gathered, products)  # rows of each working array
        self.block = max(256, WORKING_SET // (8 * max(sum(self._shape), 1)))
        self._work: list[np.ndarray] | None = None
        self._lock = threading.Lock()

    def __call__(self, columns: Sequence[np.ndarray], size: int) -> list[np.ndarray]:
        """At most ``block`` points (complex ones in working arrays of their own)."""
        dtype = np.result_type(float, *columns)
        if dtype.kind == "c" or not self._lock.acquire(blocking=False):
            return self._evaluate(columns, size, [np.empty(n * size, dtype) for n in self._shape])
        try:
            if self._work is None:
                self._work = [np.empty(n * self.block) for n in self._shape]
            return self._evaluate(columns, size, self._work)
        finally:
            self._lock.release()

    def _evaluate(self, columns: Sequence[np.ndarray], size: int, work: list[np.ndarray]) -> list[np.ndarray]:
        def rows(i: int, n: int) -> np.ndarray:  # n rows of ``size`` points, contiguous
            return work[i][: n * size].reshape(n, size)

        s = self._left.values(columns, rows(0, self._shape[0]))
        t = self._right.values(columns, rows(1, self._shape[1]))
        out = []
        for used_rows, used_cols, matrix in self._forms:
            left = s if used_rows is None else np.take(s, used_rows, axis=0, out=rows(2, len(used_rows)))
            partial = np.matmul(matrix, left, out=rows(3, matrix.shape[0]))
            partial *= t if used_cols is None else np.take(t, used_cols, axis=0, out=rows(2, len(used_cols)))
            out.append(partial.sum(axis=0))
        return out


class _Monomials:
    """The distinct monomials over some variables, each as (the row of a monomial with one degree
    less, the variable it is multiplied by); row 0 is the monomial 1."""

    def __init__(self, steps: list[tuple[int, int]]) -> None:
        self.steps = steps

    @classmethod
    def of(cls, exponents: np.ndarray, group: tuple[int, ...]) -> tuple[_Monomials, np.ndarray]:
        """The monomials (``exponents`` over ``group``, one row each) with the ones needed to build
        them; and each given monomial's row."""
        distinct, inverse = np.unique(exponents, axis=0, return_inverse=True)
        needed: set[Exponents] = set()
        for u in map(tuple, distinct.tolist()):
            while any(u) and u not in needed:
                needed.add(u)
                u = _parent(u)
        row = {(0,) * len(group): 0}
        steps = []
        for u in sorted(needed, key=lambda u: (sum(u), u)):
            steps.append((row[_parent(u)], group[_last(u)]))
            row[u] = len(steps)
        rows = np.array([row[tuple(u)] for u in distinct.tolist()], dtype=np.intp)
        return cls(steps), rows[inverse.reshape(-1)]

    def values(self, columns: Sequence[np.ndarray], out: np.ndarray) -> np.ndarray:
        """The monomials' values at the points, into ``out`` (a row each)."""
        out[0] = 1.0
        for i, (parent, variable) in enumerate(self.steps, start=1):
            np.multiply(out[parent], columns[variable], out=out[i])
        return out


def _parent(u: Exponents) -> Exponents:
    """The monomial with its last variable's degree one less: the row it is built from."""
    last = _last(u)
    return (*u[:last], u[last] - 1, *u[last + 1 :])


def _last(u: Exponents) -> int:
    """The last variable the monomial has."""
    return max(k for k, e in enumerate(u) if e)


def _gather(rows: np.ndarray, total: int) -> np.ndarray | None:
    """The rows a polynomial uses, or None for all of them in order (no copy needed)."""
    return None if len(rows) == total else rows.astype(np.intp)
