"""The verifier's logic: every property of the compiled artifact, evaluated on each estimate.

Why each number is there:
- ``value``/``satisfied``/``margin`` come from the closed forms at the point estimate, so they equal
  ``radrv eval`` on the same parameters (no model checker at runtime).
- ``confidence`` is the posterior probability that the requirement holds: the closed forms are
  evaluated, vectorised, on Monte Carlo draws from each state's Dirichlet posterior (parameters no
  posterior covers stay at the point estimate). Draws are seeded by the estimate's sequence number,
  so a replay gives the same confidences.
- ``sensitive_to`` is the parameter with the largest ``|d value / d p|`` at the point.
- ``what_if`` answers the adapter's question at a snag, "ask the user or try autonomously?". A
  second artifact holds ``"mitigation": P=? [s!=9 U s=7]`` and ``"snag": P=? [s!=9 U s=4]``; the
  first is evaluated twice with the decision parameters (the instance's, read off the chain: P5
  and P6 in the shipped model) set: HRI now is ``P5 = 1 - e, P6 = 0``, autonomous now is ``P5 =
  0, P6 = 1 - e``, where ``e`` is the learned share of the abort branch at s4 (``1 - P5 - P6``,
  floored at ``min_abort``). Keeping the abort share makes the comparison fair and
  non-degenerate: with ``e = 0`` and ``P8 < 1`` asking the user again and again succeeds with
  probability 1, which is no information. Every path to s7 passes s4, whose first visit in an
  attempt has ``t = 0``, and reaching s4 does not depend on P5 or P6, so the ratio is the success
  of the attempt's first snag, the number the adapter compares with its thresholds. An abort ends
  the attempt, so it is ``(1-e)(1-P8) / (1 - (1-e)P8)`` for HRI and ``(1-e)(1-(1-P7)^MAX_TIME)``
  for autonomous recovery (tests/test_verifier_artifact.py checks the artifact against both).
"""

from __future__ import annotations

import functools
import math
import operator
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import msgspec
from radrv.runtime import keys
from radrv.runtime.messages import (
    MITIGATIONS,
    SPEED_MODES,
    BranchPosterior,
    Estimate,
    Message,
    SpeedMode,
    Verdict,
    VerdictSet,
)
from radrv.runtime.processor import Job, Output, Processor, Topic

if TYPE_CHECKING:  # numpy is imported where statistics are computed (a closed loop without them needs none)
    import numpy as np

WHAT_IF_PROPERTIES = {"mitigation", "snag"}
Points = dict[str, dict[str, float]]  # speed mode -> the parameters' values the verdicts are at


@dataclass(frozen=True)
class Statistics:
    """What the complete set adds to the fast one."""

    confidences: dict[str, dict[str, float]]  # mode -> bounded property -> P(its bound holds)
    gradients: dict[str, dict[str, dict[str, float]]]  # mode -> property -> parameter -> d value / dp
    # per mitigation choice, P(its success reaches the abort margin): {"confidence_hri": ...}
    what_if: dict[str, float]


DEFERRED_TICK_S = 0.02  # in-process drivers: how soon a deferred confidence follows (bursts go first)


@dataclass(frozen=True)
class PropertyInfo:
    name: str  # "H1", ...
    text: str  # the PCTL text, for explanations
    bound_op: str  # "", "<", "<=", ">", ">="
    bound: float | None


class Evaluator(Protocol):
    """What the verifier needs from a compiled artifact (``ArtifactEvaluator`` below)."""

    parameters: tuple[str, ...]
    properties: tuple[PropertyInfo, ...]
    region: Mapping[str, tuple[float, float]]  # the checked range of each parameter that has one

    def evaluate(self, point: Mapping[str, float]) -> dict[str, float]:
        """Every property's value at ``point`` (``inf`` where infinite, ``nan`` where undefined)."""
        ...

    def evaluate_many(self, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every property's value at each point of the arrays."""
        ...

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        """Per property, the partial derivative by each parameter at ``point``."""
        ...


class StatisticsBackend(Protocol):
    """Computes ``statistics`` elsewhere (a child process) and must be released."""

    def __call__(self, msg: Estimate, points: Points) -> Statistics: ...

    def submit(self, msg: Estimate, points: Points) -> None:
        """Start on it now, for a call with the same arguments later; returns at once."""

    def close(self) -> None: ...


class ArtifactEvaluator:
    """A compiled artifact (``radrv.param.artifact``) seen through the ``Evaluator`` protocol."""

    def __init__(self, artifact: Any) -> None:
        self.artifact = artifact
        self.parameters: tuple[str, ...] = tuple(artifact.parameters)
        self.region: Mapping[str, tuple[float, float]] = dict(artifact.region)
        self.properties: tuple[PropertyInfo, ...] = tuple(
            PropertyInfo(p.key, p.text, p.bound[0] if p.bound else "", p.bound[1] if p.bound else None)
            for p in artifact.properties)

    def evaluate(self, point: Mapping[str, float]) -> dict[str, float]:
        return self.artifact.evaluate(point)

    def evaluate_many(self, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self.artifact.evaluate_many(points)

    def gradient(self, point: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return self.artifact.gradient(point)


_COMPARE: dict[str, Callable[[Any, float], Any]] = {
    "<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}


def holds(op: str, value: np.ndarray | float, bound: float) -> np.ndarray:
    """Element-wise truth of ``value op bound``; an undefined value never satisfies a bound."""
    import numpy as np

    v = np.asarray(value, dtype=float)
    with np.errstate(invalid="ignore"):
        ok = _COMPARE[op](v, bound)
    return ok & ~np.isnan(v)


def holds_at(op: str, value: float, bound: float) -> bool:
    """``holds`` of one value (numpy's scalar machinery costs more than the comparison)."""
    return not math.isnan(value) and bool(_COMPARE[op](value, bound))


def margin(op: str, value: float, bound: float) -> float:
    """Distance to the bound, positive on the satisfied side."""
    return bound - value if op in ("<", "<=") else value - bound


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class VerifierSettings:
    samples: int = 2000  # Monte Carlo draws per estimate for the confidence
    seed: int = 0  # base seed; the estimate's seq is added, so replays repeat exactly
    min_abort: float = 0.01  # floor of the abort share e kept in the what-if choices
    fixed: Mapping[str, float] | None = None  # values of parameters the estimator does not provide
    defer_confidence: bool = True  # publish at once, confidences in a second set from the next tick
    # the parameters of "HRI now" and "autonomous now" at the decision (the instance's); () no what-if
    decision: tuple[str, ...] = ()
    # the abort margin a mitigation's success must reach ([adapter] min_mitigation_success): each
    # choice's confidence is the posterior probability that it does
    mitigation_floor: float = 0.2
    # False: neither confidences nor gradients, only the verdicts at the point (a policy that reads
    # no confidences)
    statistics: bool = True
    # False: confidences without gradients (``radrv evaluate``: decisions read the confidences only,
    # and the gradient costs five times the verdicts)
    gradients: bool = True


class VerifierLogic(Processor):
    """Estimate in, VerdictSet out; pure and deterministic.

    The Monte Carlo confidence costs milliseconds, the rest microseconds, so by default a VerdictSet
    goes out at once with ``confidence_pending`` set and no confidences (nor gradients), and the
    same set with them follows from the next tick, or as soon as a driver that took them through
    ``offload`` has computed them: decisions never wait for statistics. Every estimate gets both,
    in order, so replays produce the same messages.
    """

    name = "verifier"
    inputs: tuple[Topic, ...] = (keys.ESTIMATE,)
    prefetches: tuple[Topic, ...] = (keys.ESTIMATE,)

    def __init__(self, evaluator: Evaluator, settings: VerifierSettings = VerifierSettings(), *,
                 what_if: Evaluator | None = None, artifact_info: Mapping[str, Any] | None = None,
                 offloaded: bool = False) -> None:
        """``offloaded``: the driver takes the pending statistics through ``offload()`` after every
        input (the service runner does), so no tick is needed to finish them."""
        self.evaluator = evaluator
        self.settings = settings
        self.what_if_evaluator = what_if
        self.artifact_info = dict(artifact_info or {})
        if what_if is not None:
            names = {p.name for p in what_if.properties}
            if not names >= WHAT_IF_PROPERTIES:
                raise ValueError(f"the what-if artifact needs properties {sorted(WHAT_IF_PROPERTIES)}, "
                                 f"has {sorted(names)}")
            if set(what_if.parameters) - set(evaluator.parameters):
                raise ValueError("the what-if artifact has parameters the main artifact lacks")
        # confidences come in a second set, later (by a tick, or through ``offload``)
        self.deferring = settings.defer_confidence and settings.statistics and settings.samples > 0
        self.tick_period_s = DEFERRED_TICK_S if self.deferring and not offloaded else None
        # where the deferred statistics are computed: here (None), or a child process
        # (``verifier.offload.ConfidenceProcess``)
        self.statistics_backend: StatisticsBackend | None = None
        self.pending: deque[tuple[Estimate, Points, VerdictSet]] = deque()
        self.last: VerdictSet | None = None
        self.skipped: dict[str, str] = {}

    def warm_up(self, statistics: bool = True) -> None:
        """Evaluate everything once: the artifact builds its evaluators lazily (hundreds of ms),
        which belongs in start-up, not in the first verdict's latency. ``statistics`` False: not
        the statistics' evaluator (a confidence child builds that itself, on its own core; a
        verifier that draws no samples never uses it)."""
        point = {p: 0.25 for p in self.evaluator.parameters}
        self._verdicts(point, SPEED_MODES[0])
        self.what_if(point)
        if statistics and self.settings.statistics and self.settings.samples > 0:
            self.warm_statistics()

    def warm_statistics(self) -> None:
        """Build the evaluator of the posterior draws (at their number of points)."""
        import numpy as np

        n = max(self.settings.samples, 1)
        draws = {p: np.full(n, 0.25) for p in self.evaluator.parameters}
        self.evaluator.evaluate_many(draws)
        self.what_if_confidences(draws)

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        assert isinstance(msg, Estimate)
        points = self.points(msg)
        missing = sorted({p for point in points.values() for p in self.evaluator.parameters
                          if p not in point})
        if missing or not points:
            self.skipped[str(msg.seq)] = f"no value for {', '.join(missing)}" if missing else "no belief"
            return []
        defer = self.deferring and _drawable(msg)
        verdicts = self.assess(msg.robot, msg.stamp_ns, msg.seq, points, pending=defer)
        if defer:
            self.pending.append((msg, points, verdicts))
        elif self.settings.statistics:
            verdicts = self.with_confidence(verdicts, self.statistics(msg, points))
        self.last = verdicts
        return [(keys.VERDICT, verdicts)]

    def assess(self, robot: str, stamp_ns: int, seq: int, points: Points, pending: bool) -> VerdictSet:
        """The fast set at ``points``: every property at each mode's point, the what-if (the
        mitigation's states are learnt at every speed alike: the first mode's point has them)."""
        region = self.evaluator.region.items()
        outside = tuple(sorted({p for point in points.values() for p, (low, high) in region
                                if not low <= point[p] <= high}))
        return VerdictSet(robot=robot, stamp_ns=stamp_ns, estimate_seq=seq,
                          verdicts=tuple(v for mode, point in points.items()
                                         for v in self._verdicts(point, mode)),
                          what_if=self.what_if(next(iter(points.values()))), confidence_pending=pending,
                          outside_region=outside)

    def prefetch(self, topic: Topic, msg: Message) -> None:
        """An estimate read ahead: its statistics begun in the child, for the set that will need them."""
        if self.statistics_backend is None or not self.deferring or not isinstance(msg, Estimate) \
                or not _drawable(msg):
            return
        points = self.points(msg)
        if points and all(len(point) == len(self.evaluator.parameters) for point in points.values()):
            self.statistics_backend.submit(msg, points)

    def tick(self, now_ns: int) -> list[Output]:
        """The pending sets completed, in order (their statistics computed together)."""
        if not self.pending:
            return []
        if self.statistics_backend is not None:
            out = [o for entry in self.pending for o in self._complete(*entry)]
        else:
            stats = self.statistics_many([(msg, points) for msg, points, _fast in self.pending])
            out = [self._finish(fast, s) for (_msg, _point, fast), s in zip(self.pending, stats, strict=True)]
        self.pending.clear()
        return out

    def offload(self) -> list[Job]:
        """The pending confidences as jobs a driver may run off its input path, in this order (the
        service runner does, so a Monte Carlo run never delays the next estimate's verdicts); what
        is taken here, ``tick`` no longer does. Each job only reads its own estimate."""
        jobs = [functools.partial(self._complete, *entry) for entry in self.pending]
        if self.statistics_backend is not None:
            for msg, points, _fast in self.pending:
                self.statistics_backend.submit(msg, points)
        self.pending.clear()
        return jobs

    def _complete(self, msg: Estimate, points: Points, fast: VerdictSet) -> list[Output]:
        backend = self.statistics_backend or self.statistics
        return [self._finish(fast, backend(msg, points))]

    def _finish(self, fast: VerdictSet, statistics: Statistics) -> Output:
        done = self.with_confidence(fast, statistics)
        if self.last is None or self.last.estimate_seq <= done.estimate_seq:  # a newer fast set stays
            self.last = done
        return keys.VERDICT, done

    def close(self) -> None:
        """Release the confidence backend when it is a child process."""
        if self.statistics_backend is not None:
            self.statistics_backend.close()
            self.statistics_backend = None

    def snapshot(self) -> dict[str, Any]:
        return {"artifact": self.artifact_info, "last": self.last, "skipped": self.skipped,
                "pending": len(self.pending)}

    def restore(self, snap: dict[str, Any]) -> None:
        """Each estimate's verdicts depend on that estimate alone: what is restored is what the
        state query shows; a snapshot with confidences still to compute cannot be resumed."""
        if int(snap["pending"]):
            raise ValueError(f"{snap['pending']} confidences were still pending")
        self.last = None if snap["last"] is None else msgspec.convert(snap["last"], VerdictSet)
        self.skipped = {str(k): str(v) for k, v in snap["skipped"].items()}

    def point(self, params: Mapping[str, float]) -> dict[str, float]:
        """The estimate's parameters plus configured fixed ones, restricted to the artifact's."""
        merged = {**(self.settings.fixed or {}), **params}
        return {p: float(merged[p]) for p in self.evaluator.parameters if p in merged}

    def points(self, msg: Estimate) -> Points:
        """Each speed mode's point, fastest first."""
        return {b.mode: self.point(b.params) for b in msg.modes}

    def _verdicts(self, point: dict[str, float], mode: SpeedMode) -> list[Verdict]:
        """What decisions need, from the closed forms at the point (no gradient: it costs four
        times the values and comes with the statistics)."""
        values = self.evaluator.evaluate(point)
        out = []
        for prop in self.evaluator.properties:
            value = float(values[prop.name])
            kw: dict[str, Any] = {}
            if prop.bound_op and prop.bound is not None:
                ok = holds_at(prop.bound_op, value, prop.bound)
                kw = {"bound_op": prop.bound_op, "bound": prop.bound, "satisfied": ok,
                      "margin": _finite(margin(prop.bound_op, value, prop.bound))}
            out.append(Verdict(name=prop.name, text=prop.text, value=_finite(value), mode=mode, **kw))
        return out

    def statistics(self, msg: Estimate, points: Points) -> Statistics:
        """What the complete set adds to the fast one: per mode the confidences and the partial
        derivatives of each property at the point, and the mitigation choices' confidences."""
        return self.statistics_many([(msg, points)])[0]

    def statistics_many(self, items: Sequence[tuple[Estimate, Points]]) -> list[Statistics]:
        """``statistics`` of several estimates, each exactly as alone (its draws are evaluated in a
        call of their own: the matrix products of the vectorised closed forms round by the shape of
        the call, so batching would change bits)."""
        out = []
        for msg, points in items:
            confidences, gradients, what_if = {}, {}, {}
            for belief in msg.modes:
                point = points[belief.mode]
                if self.settings.gradients:
                    grads = self.evaluator.gradient(point)
                    gradients[belief.mode] = {
                        prop.name: {p: g for p, g in grads.get(prop.name, {}).items() if math.isfinite(g)}
                        for prop in self.evaluator.properties}
                draws = self.posterior_draws(belief.posteriors, point, msg.seq)
                confidences[belief.mode] = self.confidences(draws)
                if belief is msg.modes[0]:  # the mitigation's states are learnt at every speed alike
                    what_if = self.what_if_confidences(draws)
            out.append(Statistics(confidences, gradients, what_if))
        return out

    def confidences(self, draws: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Per bounded property, the share of posterior draws for which its bound holds; ``{}``
        without draws."""
        if not draws:
            return {}
        import numpy as np

        sampled = self.evaluator.evaluate_many(draws)
        return {p.name: float(np.mean(holds(p.bound_op, sampled[p.name], p.bound)))
                for p in self.evaluator.properties if p.bound_op and p.bound is not None}

    def with_confidence(self, verdicts: VerdictSet, statistics: Statistics) -> VerdictSet:
        """The set with each bounded verdict's posterior probability of holding (without posteriors:
        the verdict itself, 1 or 0), each verdict's gradient and most sensitive parameter, and the
        mitigation choices' confidences."""
        done = []
        for v in verdicts.verdicts:
            grad = statistics.gradients.get(v.mode, {}).get(v.name, {})
            sensitive = max(grad, key=lambda p: (abs(grad[p]), p)) if grad else ""
            v = msgspec.structs.replace(v, gradient=grad, sensitive_to=sensitive)
            if v.bound_op and v.bound is not None:
                confidence = statistics.confidences.get(v.mode, {}).get(v.name, float(bool(v.satisfied)))
                v = msgspec.structs.replace(v, confidence=confidence)
            done.append(v)
        return msgspec.structs.replace(verdicts, verdicts=tuple(done), confidence_pending=False,
                                       what_if={**verdicts.what_if, **statistics.what_if})

    def posterior_draws(self, posteriors: Sequence[BranchPosterior], point: Mapping[str, float],
                        seq: int) -> dict[str, np.ndarray]:
        """Parameter samples from the Dirichlet posteriors, seeded by the estimate's ``seq`` (every
        mode's draws alike: a state every mode shares gets the same draws in each); ``{}`` when
        there are none to draw."""
        n = self.settings.samples
        if n <= 0 or not posteriors:
            return {}
        import numpy as np

        rng = np.random.default_rng([self.settings.seed, seq])
        draws = {p: np.full(n, v) for p, v in point.items()}
        for post in posteriors:
            alpha = np.asarray(post.alpha, dtype=float)
            if len(alpha) < 2 or np.any(alpha <= 0):
                continue  # a single branch is certain; a non-positive count has no Dirichlet
            sample = rng.dirichlet(alpha, size=n)
            for col, param in enumerate(post.params):
                if param in draws:
                    draws[param] = sample[:, col]
        return draws

    def what_if(self, point: Mapping[str, float]) -> dict[str, float]:
        """Mitigation success per snag if the adapter chose HRI now, or autonomous recovery now."""
        if not self._what_if_ready():
            return {}
        e = self._abort_share(point[self.settings.decision[0]], point[self.settings.decision[1]])
        out = {f"mitigation_success_{choice}": float(success)
               for choice, success in self._successes(point, e).items() if math.isfinite(success)}
        out["abort_share"] = e
        return out

    def what_if_confidences(self, draws: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Per mitigation choice, the share of posterior draws whose success reaches the abort
        margin; ``{}`` without draws or what-if properties."""
        if not draws or not self._what_if_ready():
            return {}
        import numpy as np

        hri, autonomous = self.settings.decision
        e = np.clip(1.0 - draws[hri] - draws[autonomous], self.settings.min_abort, 1.0)
        floor = self.settings.mitigation_floor
        with np.errstate(invalid="ignore", divide="ignore"):
            return {f"confidence_{choice}": float(np.mean(np.nan_to_num(success, nan=0.0) >= floor))
                    for choice, success in self._successes(draws, e, many=True).items()}

    def _what_if_ready(self) -> bool:
        ev, decision = self.what_if_evaluator, self.settings.decision
        return ev is not None and len(decision) == 2 and set(decision) <= set(ev.parameters)

    def _abort_share(self, p_hri: float, p_autonomous: float) -> float:
        """``e``: the learned share of the abort branch at the decision, floored at ``min_abort``."""
        return min(1.0, max(self.settings.min_abort, 1.0 - p_hri - p_autonomous))

    def _successes(self, point: Mapping[str, Any], e: Any, many: bool = False) -> dict[str, Any]:
        """Each choice's success of the attempt's first snag, ``P[U s=7] / P[U s=4]`` with the
        decision's parameters set to it (keeping the abort share ``e``); arrays when ``many``."""
        ev = self.what_if_evaluator
        assert ev is not None
        hri, autonomous = self.settings.decision
        out = {}
        for choice in MITIGATIONS:
            chosen, other = (hri, autonomous) if choice == "hri" else (autonomous, hri)
            at = {**point, chosen: 1.0 - e, other: 0.0 * e}  # 0 shaped as e (a number, or the draws')
            values = ev.evaluate_many(at) if many else ev.evaluate(at)
            snag = values["snag"]
            out[choice] = values["mitigation"] / snag if many or snag else math.nan
        return out


def _drawable(msg: Estimate) -> bool:
    """The estimate has posteriors to draw confidences from."""
    return any(b.posteriors for b in msg.modes)


def settings_from(section: Any, decision: tuple[str, str], mitigation_floor: float) -> VerifierSettings:
    """The [verifier] config section, the instance's decision parameters and the adapter's abort
    margin as settings (kept apart so tests need no config)."""
    return VerifierSettings(samples=section.confidence_samples, seed=section.seed,
                            min_abort=section.min_abort, fixed=dict(section.fixed),
                            defer_confidence=section.defer_confidence, decision=decision,
                            mitigation_floor=mitigation_floor)

