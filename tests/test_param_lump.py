"""Lumping before elimination: on hand-made chains the coarsest partition is the one worked out by
hand, and on random chains with bisimilar copies of every state the quotient gives every state
the value of the direct linear solve of the unlumped chain."""

from __future__ import annotations

import random
from fractions import Fraction

import pytest
from radrv.param.eliminate import eliminate
from radrv.param.lump import lump
from radrv.param.ratfunc import Ring
from test_param_eliminate import random_chain, solve

HALF, THIRD, QUARTER = Fraction(1, 2), Fraction(1, 3), Fraction(1, 4)
ZERO = Fraction(0)


def test_mirror_branches_lump_and_a_different_reward_splits() -> None:
    """0 branches to 1 and 2, which both go to the target 5 with 1/3 and otherwise to 3 and 4;
    3 and 4 loop on themselves with 1/2. With equal rewards, {1, 2} and {3, 4} are blocks; a
    different reward in 4 splits 3 from 4 and so 1 from 2 (they lead to different blocks)."""
    rows = [
        {1: HALF, 2: HALF},
        {5: THIRD, 3: 2 * THIRD},
        {5: THIRD, 4: 2 * THIRD},
        {3: HALF, 5: HALF},
        {4: HALF, 5: HALF},
        {5: Fraction(1)},
    ]
    transient = range(5)
    same = lump(rows, transient, dict.fromkeys(transient, Fraction(1)), 0, ZERO)
    assert same.block == {0: 0, 1: 1, 2: 1, 3: 2, 4: 2}
    assert same.rows == [{1: Fraction(1)}, {2: 2 * THIRD}, {2: HALF}]
    assert same.initial == 0
    different = lump(rows, transient, {0: 1, 1: 1, 2: 1, 3: 1, 4: 2}, 0, ZERO)
    assert sorted(different.block.values()) == [0, 1, 2, 3, 4]


def test_probabilities_are_summed_per_block() -> None:
    """1 reaches the block {3, 4} by two edges of 1/4, 2 by one edge of 1/2: they are bisimilar;
    only transient successors count (the target 5 is in b)."""
    rows = [
        {1: HALF, 2: HALF},
        {3: QUARTER, 4: QUARTER, 5: HALF},
        {3: HALF, 5: HALF},
        {5: Fraction(1)},
        {5: Fraction(1)},
        {5: Fraction(1)},
    ]
    b = {0: ZERO, 1: HALF, 2: HALF, 3: Fraction(1), 4: Fraction(1)}
    quotient = lump(rows, range(5), b, 0, ZERO)
    assert quotient.block == {0: 0, 1: 1, 2: 1, 3: 2, 4: 2}
    assert quotient.rows == [{1: Fraction(1)}, {2: HALF}, {}]
    assert quotient.b == {0: ZERO, 1: HALF, 2: Fraction(1)}


def doubled(rows: list[dict[int, Fraction]], rng: random.Random) -> list[dict[int, Fraction]]:
    """Every state ``s`` becomes ``2s`` and ``2s+1`` with ``s``'s row, each edge to ``t`` split at
    random between ``t``'s two copies: the copies are bisimilar by construction."""
    out = []
    for row in rows:
        split: dict[int, Fraction] = {}
        for t, p in row.items():
            w = Fraction(rng.randint(0, 4), 4)
            split |= {2 * t: p * w, 2 * t + 1: p * (1 - w)}
        copy = {t: p for t, p in split.items() if p}
        out += [copy, dict(copy)]
    return out


@pytest.mark.parametrize("seed", range(8))
def test_bisimilar_copies_keep_their_value(seed: int) -> None:
    rng = random.Random(seed)
    n = 10
    rows = random_chain(n, rng)
    b = {s: rows[s].get(n, ZERO) + rng.randint(0, 2) for s in range(n)}
    expected = solve(rows, list(range(n)), b)
    big = doubled(rows, rng)
    transient = list(range(2 * n))
    big_b = {s: b[s // 2] for s in transient}
    for start in (0, 7, 2 * n - 1):
        quotient = lump(big, transient, big_b, start, ZERO)
        assert len(quotient.rows) <= n
        assert quotient.block[2 * (start // 2)] == quotient.block[2 * (start // 2) + 1]
        blocks = range(len(quotient.rows))
        value = eliminate(quotient.rows, blocks, quotient.b, quotient.initial, ZERO, Fraction(1))
        assert value == expected[start // 2]


def test_parametric_probabilities_compare_as_functions() -> None:
    """With p and 1-p spelt differently on two branches, equal functions still lump (canonical form)."""
    ring = Ring(["p"])
    p = ring.gen("p")
    one = ring.one
    rows = [
        {1: one / 2, 2: one / 2},
        {1: p, 3: 1 - p},
        {2: (2 * p - p * p) / (2 - p), 3: (1 - p * p) / (1 + p)},  # p and 1-p, uncancelled
        {3: one},
    ]
    b = {0: ring.zero, 1: 1 - p, 2: 1 - p}
    quotient = lump(rows, range(3), b, 0, ring.zero)
    assert quotient.block == {0: 0, 1: 1, 2: 1}
    assert quotient.rows == [{1: one}, {1: p}]
