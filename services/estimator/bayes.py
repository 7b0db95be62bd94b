"""Bayesian learning with observation ageing, exactly the paper's update, in O(1) memory per state.

For a state with branches j, the paper's estimate after k observations is

    p_j^(k) = c0/(c0+k) * p_j^(0) + k/(c0+k) * (sum_l w_l x_j^(l)) / (sum_l w_l),   w_l = alpha^-(t_k - t_l)

Both sums are kept recursively: when an observation arrives dt after the previous one, every old
weight is multiplied by alpha^-dt and the new one enters with weight 1. That is the same value as the
formula over the whole history, without storing it. Each observation is one branch (x = 1 for it,
0 for the others), so the aged means sum to 1 and so do the estimates when the priors do.
"""

from __future__ import annotations

import math
from typing import Any

from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import EstimatorSection
from radrv.runtime.instance import Branch, Instance, label
from radrv.runtime.messages import (
    SPEED_MODES,
    BranchPosterior,
    Estimate,
    Message,
    ModeBelief,
    SpeedMode,
    Transition,
)
from radrv.runtime.processor import Output, Processor, Topic


class StateBelief:
    """Aged evidence about one state's branches: per-branch weighted sums, total weight, count."""

    def __init__(self, priors: tuple[float, ...]) -> None:
        self.priors = priors
        self.sums = [0.0] * len(priors)  # sum_l w_l x_j^(l), aged to the last observation
        self.weight = 0.0  # sum_l w_l
        self.count = 0  # k
        self.last_t: float | None = None  # t_k

    def __deepcopy__(self, memo: dict[int, Any]) -> StateBelief:
        """Floats, a tuple and one list: copied directly (``replay --check`` copies the estimator to
        try histories, and the generic copy rebuilds each belief through ``__reduce__``)."""
        new = StateBelief(self.priors)
        new.sums, new.weight, new.count, new.last_t = list(self.sums), self.weight, self.count, self.last_t
        return new

    def observe(self, branch: int, t: float, alpha: float) -> None:
        if self.last_t is not None:
            if t < self.last_t:
                raise ValueError(f"observation time {t} is before the previous one {self.last_t}")
            decay = alpha ** -(t - self.last_t)
            self.sums = [s * decay for s in self.sums]
            self.weight *= decay
        self.sums[branch] += 1.0
        self.weight += 1.0
        self.count += 1
        self.last_t = t

    def estimate(self, c0: float) -> list[float]:
        if self.count == 0:
            return list(self.priors)
        k = self.count
        # The clamp only ever removes a rounding ulp: both weights sum to 1, each mean is in [0, 1].
        return [min(1.0, c0 / (c0 + k) * p0 + k / (c0 + k) * s / self.weight)
                for p0, s in zip(self.priors, self.sums, strict=True)]

    def dirichlet(self, c0: float) -> list[float]:
        """Posterior concentration: the prior as c0 pseudo-observations plus the aged counts."""
        return [c0 * p0 + s for p0, s in zip(self.priors, self.sums, strict=True)]


def _state_priors(priors: dict[str, float], branches: tuple[Branch, ...]) -> tuple[float, ...]:
    named = [priors[b.param] for b in branches if b.param]
    # The configuration allows the named priors to exceed 1 by rounding; the complement stays >= 0.
    return tuple(priors[b.param] if b.param else max(0.0, 1.0 - sum(named)) for b in branches)


class _Views(dict[SpeedMode, ModeBelief]):
    """Each mode's belief as published, made on demand: a copy starts empty (``replay --check``
    copies the estimator to try histories; the beliefs are what it needs)."""

    def __deepcopy__(self, memo: dict[int, Any]) -> _Views:
        return _Views()


class EstimatorLogic(Processor):
    """Processor: observed transitions in, an Estimate of every parameter at every speed mode out
    after each piece of evidence.

    The states in which the robot dresses (the instance's dressing states) are learnt per speed
    mode: each step out of one is credited to the mode it began in (``Transition.mode``), since the
    world's snag risk depends on the speed. The other states (the mitigation, home) are learnt once
    and appear in every mode alike: no speed is in force there. The first tick publishes the priors
    (sequence 0) so the verifier has something to judge at once.
    """

    name = "estimator"
    inputs: tuple[Topic, ...] = (keys.TRANSITION,)
    tick_period_s = 1.0

    def __init__(self, robot: str, config: EstimatorSection, instance: Instance,
                 carry_over: bool = False) -> None:
        self.robot = keys.check_robot_id(robot)
        # its state is a person's beliefs, carried from session to session (``--user``): a restore
        # begins a new session
        self.carry_over = carry_over
        self.config = config
        self.instance = instance
        shared = {s: StateBelief(_state_priors(config.priors, branches))
                  for s, branches in instance.branches.items() if s not in instance.dressing}
        self.beliefs: dict[SpeedMode, dict[int, StateBelief]] = {}
        for mode in SPEED_MODES:
            priors = mode_priors(config, instance, mode)
            self.beliefs[mode] = {
                s: shared[s] if s in shared else StateBelief(_state_priors(priors, branches))
                for s, branches in instance.branches.items()}
        # the prior's weight in observations, per state: [estimator] c0, or its state_c0 entry
        unknown = sorted(set(config.state_c0) - {label(s) for s in instance.branches})
        if unknown:
            raise RadrvError(f"estimator.state_c0.{unknown[0]}: no learnt state of the model is "
                             f"{unknown[0]} (they are {', '.join(label(s) for s in instance.branches)})")
        self.c0 = {s: config.state_c0.get(label(s), config.c0) for s in instance.branches}
        self.seq = 0
        self.published = False
        self.ignored = 0  # transitions that are not evidence for a parameter (deterministic ones)
        # steps the verified model cannot make (Transition.conforms false): learnt from when they are
        # a branch of their state (the branch probabilities do not depend on the model's counters, so
        # a segment more than the model allows is still evidence for P9 or P2), counted either way
        self.nonconforming = 0
        self._views = _Views()  # by mode (``_view``)

    def _time(self, belief: StateBelief, msg: Transition) -> float:
        if self.config.time_unit == "seconds":
            return msg.stamp_ns / 1e9
        return float(belief.count + 1)

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        assert isinstance(msg, Transition)
        self.nonconforming += not msg.conforms
        index = self.instance.branch_index(msg.src, msg.dst)
        if index is None:
            self.ignored += 1
            return []
        belief = self.beliefs[msg.mode][msg.src]
        belief.observe(index, self._time(belief, msg), self.config.alpha)
        if msg.src in self.instance.dressing:
            self._views.pop(msg.mode, None)
        else:
            self._views.clear()
        return [self._estimate(msg.stamp_ns)]

    def tick(self, now_ns: int) -> list[Output]:
        if self.published:
            return []
        return [self._estimate(now_ns)]

    def params(self, mode: SpeedMode) -> dict[str, float]:
        """Every parameter's estimate at ``mode``, in the instance's order."""
        return self._view(mode).params

    def _view(self, mode: SpeedMode) -> ModeBelief:
        """A mode's belief, as published: made again only once it has learnt (an estimate follows
        every observation, and each changes one state)."""
        view = self._views.get(mode)
        if view is None:
            posteriors, estimates = [], {}
            for state, belief in self.beliefs[mode].items():
                branches, c0 = self.instance.branches[state], self.c0[state]
                posteriors.append(BranchPosterior(state=state, targets=tuple(b.dst for b in branches),
                                                  params=tuple(b.param for b in branches),
                                                  alpha=tuple(belief.dirichlet(c0))))
                estimates.update((b.param, p) for b, p in zip(branches, belief.estimate(c0), strict=True)
                                 if b.param)
            view = self._views[mode] = ModeBelief(
                mode=mode, params={p: estimates[p] for p in self.instance.params},
                observations={label(s): b.count for s, b in self.beliefs[mode].items()},
                posteriors=tuple(posteriors))
        return view

    def _estimate(self, stamp_ns: int) -> Output:
        self.published = True
        msg = Estimate(robot=self.robot, stamp_ns=stamp_ns, seq=self.seq,
                       modes=tuple(self._view(mode) for mode in SPEED_MODES))
        self.seq += 1
        return keys.ESTIMATE, msg

    def snapshot(self) -> dict[str, Any]:
        """Everything needed to resume learning after a restart (JSON-serialisable): each mode's
        beliefs of the dressing states, and the beliefs every mode shares."""
        def saved(b: StateBelief) -> dict[str, Any]:
            return {"sums": b.sums, "weight": b.weight, "count": b.count, "last_t": b.last_t}

        dressing = self.instance.dressing
        return {
            "seq": self.seq,
            "params": {mode: self.params(mode) for mode in SPEED_MODES},
            "ignored": self.ignored,
            "nonconforming": self.nonconforming,
            "beliefs": {mode: {label(s): saved(b) for s, b in self.beliefs[mode].items() if s in dressing}
                        for mode in SPEED_MODES},
            "shared": {label(s): saved(b) for s, b in self.beliefs[SPEED_MODES[0]].items()
                       if s not in dressing},
        }

    def restore(self, snap: dict[str, Any]) -> None:
        """Resume from ``snapshot()``; the priors stay those of the current configuration. Carrying
        a person's beliefs over (``carry_over``), the snapshot is the end of their last session and
        this is a new one: the sequence goes on from it all the same."""
        self._views.clear()
        dressing = self.instance.dressing
        for mode in SPEED_MODES:
            for s, belief in self.beliefs[mode].items():
                where = f"beliefs.{mode}.{label(s)}" if s in dressing else f"shared.{label(s)}"
                table = snap["beliefs"][mode] if s in dressing else snap["shared"]
                _restore_belief(belief, table[label(s)], where)
        self.seq = int(snap["seq"])
        self.published = False  # resumed (a restart, a replica taking over): it says where it is
        self.ignored = int(snap.get("ignored", 0))
        self.nonconforming = int(snap.get("nonconforming", 0))
        if self.carry_over and self.config.time_unit == "seconds":
            # a person's next session: its clock is its own, and the time between the sessions
            # ages nothing (each state's next observation follows its last one at once)
            for beliefs in self.beliefs.values():
                for belief in beliefs.values():
                    belief.last_t = None


def _restore_belief(belief: StateBelief, saved: dict[str, Any], where: str) -> None:
    sums = [float(x) for x in saved["sums"]]
    if len(sums) != len(belief.sums) or not all(math.isfinite(x) and x >= 0 for x in sums):
        raise ValueError(f"snapshot {where}.sums: need {len(belief.sums)} finite non-negative numbers")
    weight, count = float(saved["weight"]), int(saved["count"])
    last_t = None if saved["last_t"] is None else float(saved["last_t"])
    if not (math.isfinite(weight) and count >= 0 and (weight > 0 or weight == count == 0)
            and math.isfinite(last_t or 0.0)):
        raise ValueError(f"snapshot {where}: need a count >= 0, a finite weight > 0 once it counts "
                         "observations, a finite last_t")
    belief.sums, belief.weight, belief.count, belief.last_t = sums, weight, count, last_t


def mode_priors(config: EstimatorSection, instance: Instance, mode: SpeedMode) -> dict[str, float]:
    """The priors of ``mode``: ``[estimator] priors`` with the mode's ``mode_priors`` on top, which
    may name only parameters of the dressing states (the others are learnt at every speed alike)."""
    instance.check_priors(config.priors)
    override = config.mode_priors.get(mode, {})
    per_mode = {b.param for s in instance.dressing for b in instance.branches.get(s, ()) if b.param}
    shared = sorted(set(override) - per_mode)
    if shared:
        param = shared[0]
        where = "is no parameter of the model" if param not in instance.params else \
            f"is learnt at every speed alike ({label(instance.state_of_param(param))} is no dressing state)"
        raise RadrvError(f"estimator.mode_priors.{mode}.{param}: {param} {where}")
    priors = {**config.priors, **override}
    instance.check_priors(priors, f"estimator.mode_priors.{mode}" if override else "estimator.priors")
    return priors
