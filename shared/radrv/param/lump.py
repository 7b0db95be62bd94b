"""Exact lumping of ``x = b + P x`` before state elimination: one state per bisimulation class.

Two transient states with the same ``b`` whose probabilities into every block of a partition
agree have the same value (ordinary lumpability, Kemeny & Snell; the strong probabilistic
bisimulation of Larsen & Skou, which Storm applies with ``--bisimulation``). The coarsest such
partition is found by signature-based partition refinement: start from the classes of ``b`` and
split each block by its states' maps "block -> probability into it" until nothing splits.
Because ``b`` already holds what a property's labels and rewards contribute (one-step
probability into the target, or the reward earned), the quotient preserves exactly what the
query asks, and its solution is the original one.

Rings of identical processes with shared parameters (Herman's) are where it pays: states
related by a rotation, and more, are bisimilar. hermanP9's 495 states left for its expected
steps to stability lump to 54, and elimination, cubic in the size of a dense component, becomes
cheap. Values must be hashable and canonical (``RatFunc``, ``Fraction``) so that equal
probabilities are recognised as equal.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Hashable, Mapping, Sequence
from typing import Any

import msgspec


class Quotient(msgspec.Struct, frozen=True):
    """The lumped system: blocks numbered ``0..len(rows)-1``, each with its row and ``b``."""

    rows: list[dict[int, Any]]
    b: dict[int, Any]
    initial: int
    block: dict[int, int]  # original state -> its block


def lump(
    rows: Sequence[Mapping[int, Any]],
    transient: Collection[int],
    b: Mapping[int, Any],
    initial: int,
    zero: Any,
) -> Quotient:
    """The coarsest lumping of the system on ``transient`` that respects ``b`` (successors outside
    ``transient`` are ignored, as ``eliminate`` ignores them: the caller folded them into ``b``;
    ``rows`` hold no zero probabilities)."""
    order = sorted(transient)  # numbering independent of set iteration order
    block = _classes({s: b.get(s, zero) for s in order})
    _refine(rows, order, block, zero)
    block = _classes(block)  # blocks renumbered by their first state
    first: dict[int, int] = {}
    for s in order:
        first.setdefault(block[s], s)
    quotient = [dict(_signature(rows[s], block, zero)) for s in first.values()]
    return Quotient(quotient, {k: b.get(s, zero) for k, s in first.items()}, block[initial], block)


def _refine(rows: Sequence[Mapping[int, Any]], order: list[int], block: dict[int, int], zero: Any) -> None:
    """Split the blocks of ``block`` (in place) until every block's states share one signature.

    Only a state one of whose successors changed block can change signature, so each round
    recomputes just those (``dirty``); a block's untouched states keep its ``common`` signature,
    and the group that matches it (or the largest, if none is untouched) keeps the block's number.
    The coarsest stable partition is unique, so the order states are visited in does not matter.
    """
    preds: dict[int, list[int]] = {s: [] for s in order}
    for s in order:
        for t in rows[s]:
            if t in preds:
                preds[t].append(s)
    size = Counter(block.values())
    common: dict[int, Hashable] = {}
    dirty = set(order)
    while dirty:
        touched: dict[int, dict[Hashable, list[int]]] = {}
        for s in dirty:
            groups = touched.setdefault(block[s], {})
            groups.setdefault(_signature(rows[s], block, zero), []).append(s)
        moved: list[int] = []
        for k, groups in touched.items():
            untouched = sum(len(g) for g in groups.values()) < size[k]
            stay = common[k] if untouched else max(groups, key=lambda g: len(groups[g]))
            common[k] = stay
            for signature, states in groups.items():
                if signature == stay:
                    continue
                new = len(size)
                common[new], size[new] = signature, len(states)
                size[k] -= len(states)
                for s in states:
                    block[s] = new
                moved += states
        dirty = {u for s in moved for u in preds[s]}


def _signature(row: Mapping[int, Any], block: Mapping[int, int], zero: Any) -> frozenset[tuple[int, Any]]:
    """The probability of moving into each block (transient successors only; a sum that cancels
    to zero is dropped, so it compares equal to no edge)."""
    sums: dict[int, Any] = {}
    merged = False
    for t, p in row.items():
        k = block.get(t)
        if k is None:
            continue
        if k in sums:
            sums[k] = sums[k] + p
            merged = True
        else:
            sums[k] = p
    if merged:
        return frozenset((k, v) for k, v in sums.items() if v != zero)
    return frozenset(sums.items())


def _classes(keys: Mapping[int, Hashable]) -> dict[int, int]:
    """Number the distinct keys in first-seen order and map each state to its key's number."""
    numbers: dict[Hashable, int] = {}
    return {s: numbers.setdefault(key, len(numbers)) for s, key in keys.items()}
