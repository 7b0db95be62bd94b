"""Population priors from recorded sessions, by empirical Bayes (``radrv priors``).

Each learnt state's observed steps are counted per session (a recording's robot) and, for the
dressing states, per speed mode, as the estimator credits them (``Transition.mode``). The counts of
the sessions are taken as draws from one Dirichlet-multinomial: the prior mean of each branch is
its pooled frequency (with half an observation added to every branch, so a branch never seen keeps
a little mass), and the prior weight (``state_c0``, in observations) is the one that maximises the
marginal likelihood of the sessions' counts, searched over ``[MIN_WEIGHT, MAX_WEIGHT]``: sessions
that agree more than chance allows give a heavy prior, sessions that differ a light one. The
dressing states get one weight for both modes, each mode its own mean (``mode_priors``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.instance import Branch, Instance, label
from radrv.runtime.messages import SPEED_MODES, Transition

MIN_WEIGHT = 1.0  # a prior of less than one observation's weight says nothing
MAX_WEIGHT = 1000.0  # sessions that agree exactly make any weight likelier: this is where it stops
SMOOTHING = 0.5  # observations added to each branch's pooled count


@dataclass(frozen=True)
class StatePrior:
    """One learnt state's fitted prior."""

    state: int
    weight: float  # prior weight in observations
    means: Mapping[str, tuple[float, ...]]  # per mode ("" where every mode shares it), each branch's mean
    sessions: int  # sessions with at least one observation of the state
    observations: int


Counts = dict[tuple[str, int], list[int]]  # (mode or "", state) -> per-branch counts, of one session


def session_counts(transitions: Iterable[Transition], instance: Instance) -> Counts:
    """One session's steps, per (mode, state) and branch; the mode "" for a state every mode shares."""
    out: Counts = {}
    for t in transitions:
        index = instance.branch_index(t.src, t.dst)
        if index is None:
            continue
        mode = t.mode if t.src in instance.dressing else ""
        row = out.setdefault((mode, t.src), [0] * len(instance.branches[t.src]))
        row[index] += 1
    return out


def _log_marginal(weight: float, means: Sequence[float], rows: Sequence[Sequence[int]]) -> float:
    """log P(rows | Dirichlet(weight * means)), each row a session's counts (up to constants)."""
    alpha = [weight * m for m in means]
    total = sum(alpha)
    out = 0.0
    for row in rows:
        out += math.lgamma(total) - math.lgamma(total + sum(row))
        out += sum(math.lgamma(a + n) - math.lgamma(a) for a, n in zip(alpha, row, strict=True) if n)
    return out


def _best_weight(groups: Sequence[tuple[Sequence[float], Sequence[Sequence[int]]]]) -> float:
    """The weight maximising the summed marginal likelihood of the groups (a mean and its rows
    each): a log-spaced grid, then golden-section search around its best point."""
    def score(log_w: float) -> float:
        return sum(_log_marginal(math.exp(log_w), means, rows) for means, rows in groups)

    lo, hi = math.log(MIN_WEIGHT), math.log(MAX_WEIGHT)
    grid = [lo + (hi - lo) * i / 40 for i in range(41)]
    best = max(range(len(grid)), key=lambda i: score(grid[i]))
    a, b = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    golden = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        c, d = b - golden * (b - a), a + golden * (b - a)
        if score(c) >= score(d):
            b = d
        else:
            a = c
    return math.exp((a + b) / 2)


def fit(sessions: Sequence[Counts], instance: Instance) -> list[StatePrior]:
    """Each learnt state's prior, from the sessions' counts (states never observed are left out)."""
    out = []
    for state in instance.branches:
        modes = SPEED_MODES if state in instance.dressing else ("",)
        groups, means = [], {}
        for mode in modes:
            rows = [s[(mode, state)] for s in sessions if (mode, state) in s]
            if not rows:
                continue
            pooled = [sum(col) + SMOOTHING for col in zip(*rows, strict=True)]
            mean = tuple(x / sum(pooled) for x in pooled)
            means[mode] = mean
            groups.append((mean, rows))
        if not groups:
            continue
        observed = [r for _, rows in groups for r in rows]
        out.append(StatePrior(state, _best_weight(groups), means, len(observed),
                              sum(sum(r) for r in observed)))
    return out


def learn(paths: Sequence[Path], instance: Instance) -> tuple[list[StatePrior], int]:
    """The priors of the sessions recorded in ``paths``, and how many sessions there were; a
    recording without transitions is an error naming it."""
    from radrv.record.session import read_session

    sessions = []
    for path in paths:
        robots = read_session(path).robots
        found = [session_counts(data.transitions, instance) for data in robots.values() if data.transitions]
        if not found:
            raise RadrvError(f"{path}: no transitions (rad/<robot>/{'/'.join(keys.TRANSITION)}) to learn "
                             "priors from")
        sessions += found
    return fit(sessions, instance), len(sessions)


def estimator_section(priors: Sequence[StatePrior], instance: Instance, base: Mapping[str, float],
                      c0: float) -> dict[str, object]:
    """The ``[estimator]`` values the priors make: ``priors`` (nominal's where the modes differ;
    ``base``'s for a state never observed), ``mode_priors`` (compliant's), ``c0`` and ``state_c0``."""
    values = dict(base)
    compliant: dict[str, float] = {}
    weights: dict[str, float] = {}
    for p in priors:
        branches = instance.branches[p.state]
        weights[label(p.state)] = round(p.weight, 1)
        first = p.means.get("", p.means.get(SPEED_MODES[0]))
        if first is not None:
            values.update(_named(branches, first))
        if p.state in instance.dressing and SPEED_MODES[1] in p.means:
            compliant.update(_named(branches, p.means[SPEED_MODES[1]]))
    out: dict[str, object] = {"c0": c0, "state_c0": weights, "priors": values}
    if compliant:
        out["mode_priors"] = {SPEED_MODES[1]: compliant}
    return out


def _named(branches: Sequence[Branch], means: Sequence[float]) -> dict[str, float]:
    """The named branches' means, rounded down to 5 decimals (a state's never sum past one)."""
    return {b.param: math.floor(m * 1e5) / 1e5 for b, m in zip(branches, means, strict=True) if b.param}
