"""Central credible intervals of Beta marginals, exactly and for many at once, without SciPy.

Each branch probability of a Dirichlet posterior Dir(alpha) is Beta(alpha_i, sum(alpha) - alpha_i)
on its own. Its quantiles invert the regularised incomplete beta function, evaluated here by its
continued fraction (modified Lentz) on whole arrays and inverted by bisection: the report draws
one band per parameter and estimate, thousands in a long recording.
"""

from __future__ import annotations

import math

import numpy as np

_TINY = 1e-300
_EPS = 1e-14
_MAX_TERMS = 10_000  # the fraction needs O(sqrt(max(a, b))) terms; ageing keeps the counts modest
_BISECTIONS = 48  # 2**-48 of the unit interval: far below what a plot or a table shows


def _fraction(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The continued fraction of I_x(a, b), convergent for x < (a + 1) / (a + b + 2)."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = np.ones_like(x)
    d = 1.0 - qab * x / qap
    d = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
    h = d.copy()
    with np.errstate(all="ignore"):  # converged entries keep iterating, unused, until all have
        return _lentz(a, b, x, qab, qap, qam, c, d, h)


def _lentz(a: np.ndarray, b: np.ndarray, x: np.ndarray, qab: np.ndarray, qap: np.ndarray, qam: np.ndarray,
           c: np.ndarray, d: np.ndarray, h: np.ndarray) -> np.ndarray:
    todo = np.ones(x.shape, dtype=bool)
    for m in range(1, _MAX_TERMS + 1):
        m2 = 2 * m
        for aa in (m * (b - m) * x / ((qam + m2) * (a + m2)),
                   -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + aa * d
            d = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
            c = 1.0 + aa / c
            c = np.where(np.abs(c) < _TINY, _TINY, c)
            step = d * c
            h = np.where(todo, h * step, h)
        todo &= np.abs(step - 1.0) > _EPS
        if not todo.any():
            return h
    raise ArithmeticError("the incomplete beta fraction did not converge")


def _log_beta(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.vectorize(lambda p, q: math.lgamma(p) + math.lgamma(q) - math.lgamma(p + q))(a, b)


def regularized_beta(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """I_x(a, b), the Beta(a, b) distribution function at x, elementwise (a, b > 0)."""
    a, b, x = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(x, float))
    return _cdf(a, b, _log_beta(a, b), x)


def _cdf(a: np.ndarray, b: np.ndarray, lbeta: np.ndarray, x: np.ndarray) -> np.ndarray:
    inside = (x > 0) & (x < 1)
    xs = np.where(inside, x, 0.5)
    log_front = a * np.log(xs) + b * np.log1p(-xs) - lbeta
    flip = xs >= (a + 1.0) / (a + b + 2.0)  # there the fraction of the mirrored function converges
    pa, pb, px = np.where(flip, b, a), np.where(flip, a, b), np.where(flip, 1.0 - xs, xs)
    part = np.exp(log_front) * _fraction(pa, pb, px) / pa
    value = np.where(flip, 1.0 - part, part)
    return np.where(inside, value, np.where(x <= 0, 0.0, 1.0))


def beta_quantile(a: np.ndarray, b: np.ndarray, q: float) -> np.ndarray:
    """The q-quantile of Beta(a, b), elementwise."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    if np.any(a <= 0) or np.any(b <= 0):
        raise ValueError("Beta parameters must be positive")
    lbeta = _log_beta(a, b)
    low, high = np.zeros(a.shape), np.ones(a.shape)
    for _ in range(_BISECTIONS):
        mid = (low + high) / 2
        below = _cdf(a, b, lbeta, mid) < q
        low, high = np.where(below, mid, low), np.where(below, high, mid)
    return (low + high) / 2


def central_interval(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) bounds holding ``level`` of each Beta(a, b) between them, equal tails."""
    tail = (1.0 - level) / 2
    return beta_quantile(a, b, tail), beta_quantile(a, b, 1.0 - tail)
