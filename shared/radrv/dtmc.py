"""The explicit DTMC: what the builder produces and both engines (numeric and parametric) consume.

Values ``V`` are exact ``Fraction``s for numeric models, floats in floating-point mode, and the
parametric engine's rational functions when parameters are left open.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Generic, TypeVar

import msgspec

from radrv.errors import Pos, RadrvError

if TYPE_CHECKING:  # a runtime import would be circular: radrv.prism's builder imports this module
    from radrv.prism.ast import Expr

V = TypeVar("V")


def _nothing_sat(e: Expr) -> frozenset[int]:
    return frozenset()


def _no_value(e: Expr) -> object:
    return None


class ExplicitDTMC(msgspec.Struct, Generic[V]):
    variables: tuple[str, ...]
    states: list[tuple[int, ...]]  # valuations in variable order (bools as 0/1), index = state id
    initial: list[int]
    rows: list[dict[int, V]]  # rows[s][t] = P(s, t); each row sums to 1
    # reward structures in declaration order (the first is the default for R=?); per state:
    state_rewards: dict[str, list[V]] = msgspec.field(default_factory=dict)
    transition_rewards: dict[str, list[V]] = msgspec.field(default_factory=dict)  # expected one-step value
    deadlocks: list[int] = msgspec.field(default_factory=list)  # states given a self-loop by the builder
    sat: Callable[[Expr], frozenset[int]] = _nothing_sat
    # evaluates a closed expression (constants only), e.g. a bound or a step count in a property:
    value_of: Callable[[Expr], object] = _no_value

    @property
    def num_states(self) -> int:
        return len(self.states)

    @property
    def num_transitions(self) -> int:
        return sum(len(r) for r in self.rows)

    def reward_name(self, reward: str | int | None, pos: Pos) -> str:
        """The structure ``R{...}`` refers to: by name, by 1-based number, or (None) the first one."""
        names = list(dict.fromkeys([*self.state_rewards, *self.transition_rewards]))
        if not names:
            raise RadrvError("the model has no reward structure", pos)
        if reward is None:
            return names[0]
        if isinstance(reward, int):
            if not 1 <= reward <= len(names):
                raise RadrvError(f"no reward structure number {reward} (the model has {len(names)})", pos)
            return names[reward - 1]
        if reward not in names:
            known = ", ".join(f'"{n}"' for n in names)
            raise RadrvError(f'no reward structure "{reward}" (the model has {known})', pos)
        return reward
