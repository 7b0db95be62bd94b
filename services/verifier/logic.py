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
from radrv.runtime.messages import Estimate, Message, Verdict, VerdictSet
from radrv.runtime.processor import Job, Output, Processor, Topic

if TYPE_CHECKING:  # numpy is imported where statistics are computed (a closed loop without them needs none)
    import numpy as np

WHAT_IF_PROPERTIES = {"mitigation", "snag"}
Statistics = tuple[dict[str, float], dict[str, dict[str, float]]]  # confidences, gradients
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

    def __call__(self, msg: Estimate, point: dict[str, float]) -> Statistics: ...

    def submit(self, msg: Estimate, point: dict[str, float]) -> None:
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
    # False: neither confidences nor gradients, only the verdicts at the point (``radrv evaluate``:
    # decisions read neither, and the gradient costs five times the verdicts)
    statistics: bool = True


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
        self.pending: deque[tuple[Estimate, dict[str, float], VerdictSet]] = deque()
        self.last: VerdictSet | None = None
        self.skipped: dict[str, str] = {}

    def warm_up(self, statistics: bool = True) -> None:
        """Evaluate everything once: the artifact builds its evaluators lazily (hundreds of ms),
        which belongs in start-up, not in the first verdict's latency. ``statistics`` False: not
        the statistics' evaluator (a confidence child builds that itself, on its own core; a
        verifier that draws no samples never uses it)."""
        point = {p: 0.25 for p in self.evaluator.parameters}
        self._verdicts(point)
        self.what_if(point)
        if statistics and self.settings.statistics and self.settings.samples > 0:
            self.warm_statistics()

    def warm_statistics(self) -> None:
        """Build the evaluator of the posterior draws (at their number of points)."""
        import numpy as np

        n = max(self.settings.samples, 1)
        self.evaluator.evaluate_many({p: np.full(n, 0.25) for p in self.evaluator.parameters})

    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        assert isinstance(msg, Estimate)
        point = self.point(msg.params)
        missing = [p for p in self.evaluator.parameters if p not in point]
        if missing:
            self.skipped[str(msg.seq)] = f"no value for {', '.join(missing)}"
            return []
        defer = self.deferring and bool(msg.posteriors)
        outside = tuple(p for p, (low, high) in self.evaluator.region.items() if not low <= point[p] <= high)
        verdicts = VerdictSet(robot=msg.robot, stamp_ns=msg.stamp_ns, estimate_seq=msg.seq,
                              verdicts=tuple(self._verdicts(point)), what_if=self.what_if(point),
                              confidence_pending=defer, outside_region=outside)
        if defer:
            self.pending.append((msg, point, verdicts))
        elif self.settings.statistics:
            verdicts = self.with_confidence(verdicts, *self.statistics(msg, point))
        self.last = verdicts
        return [(keys.VERDICT, verdicts)]

    def prefetch(self, topic: Topic, msg: Message) -> None:
        """An estimate read ahead: its statistics begun in the child, for the set that will need them."""
        if self.statistics_backend is None or not self.deferring or not isinstance(msg, Estimate) \
                or not msg.posteriors:
            return
        point = self.point(msg.params)
        if len(point) == len(self.evaluator.parameters):
            self.statistics_backend.submit(msg, point)

    def tick(self, now_ns: int) -> list[Output]:
        """The pending sets completed, in order (their statistics computed together)."""
        if not self.pending:
            return []
        if self.statistics_backend is not None:
            out = [o for entry in self.pending for o in self._complete(*entry)]
        else:
            stats = self.statistics_many([(msg, point) for msg, point, _fast in self.pending])
            out = [self._finish(fast, s) for (_msg, _point, fast), s in zip(self.pending, stats, strict=True)]
        self.pending.clear()
        return out

    def offload(self) -> list[Job]:
        """The pending confidences as jobs a driver may run off its input path, in this order (the
        service runner does, so a Monte Carlo run never delays the next estimate's verdicts); what
        is taken here, ``tick`` no longer does. Each job only reads its own estimate."""
        jobs = [functools.partial(self._complete, *entry) for entry in self.pending]
        if self.statistics_backend is not None:
            for msg, point, _fast in self.pending:
                self.statistics_backend.submit(msg, point)
        self.pending.clear()
        return jobs

    def _complete(self, msg: Estimate, point: dict[str, float], fast: VerdictSet) -> list[Output]:
        backend = self.statistics_backend or self.statistics
        return [self._finish(fast, backend(msg, point))]

    def _finish(self, fast: VerdictSet, statistics: Statistics) -> Output:
        done = self.with_confidence(fast, *statistics)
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

    def _verdicts(self, point: dict[str, float]) -> list[Verdict]:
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
            out.append(Verdict(name=prop.name, text=prop.text, value=_finite(value), **kw))
        return out

    def statistics(self, msg: Estimate, point: Mapping[str, float]) -> Statistics:
        """What the complete set adds to the fast one: confidences and the finite partial
        derivatives of each property at the point."""
        return self.statistics_many([(msg, point)])[0]

    def statistics_many(self, items: Sequence[tuple[Estimate, Mapping[str, float]]]) -> list[Statistics]:
        """``statistics`` of several estimates, each exactly as alone (its draws are evaluated in a
        call of their own: the matrix products of the vectorised closed forms round by the shape of
        the call, so batching would change bits)."""
        out = []
        for msg, point in items:
            grads = self.evaluator.gradient(point)
            finite = {prop.name: {p: g for p, g in grads.get(prop.name, {}).items() if math.isfinite(g)}
                      for prop in self.evaluator.properties}
            out.append((self.confidences(msg, point), finite))
        return out

    def confidences(self, msg: Estimate, point: Mapping[str, float]) -> dict[str, float]:
        """Per bounded property, the share of posterior draws for which its bound holds; ``{}`` for
        an estimate without posteriors to draw from."""
        draws = self.posterior_draws(msg, point)
        if not draws:
            return {}
        import numpy as np

        sampled = self.evaluator.evaluate_many(draws)
        return {p.name: float(np.mean(holds(p.bound_op, sampled[p.name], p.bound)))
                for p in self.evaluator.properties if p.bound_op and p.bound is not None}

    def with_confidence(self, verdicts: VerdictSet, confidences: Mapping[str, float],
                        gradients: Mapping[str, dict[str, float]]) -> VerdictSet:
        """The set with each bounded verdict's posterior probability of holding (without posteriors:
        the verdict itself, 1 or 0), and each verdict's gradient and most sensitive parameter."""
        done = []
        for v in verdicts.verdicts:
            grad = gradients.get(v.name, {})
            sensitive = max(grad, key=lambda p: (abs(grad[p]), p)) if grad else ""
            v = msgspec.structs.replace(v, gradient=grad, sensitive_to=sensitive)
            if v.bound_op and v.bound is not None:
                v = msgspec.structs.replace(v, confidence=confidences.get(v.name, float(bool(v.satisfied))))
            done.append(v)
        return msgspec.structs.replace(verdicts, verdicts=tuple(done), confidence_pending=False)

    def posterior_draws(self, msg: Estimate, point: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Parameter samples from the Dirichlet posteriors; ``{}`` when there are none to draw."""
        n = self.settings.samples
        if n <= 0 or not msg.posteriors:
            return {}
        import numpy as np

        rng = np.random.default_rng([self.settings.seed, msg.seq])
        draws = {p: np.full(n, v) for p, v in point.items()}
        for post in msg.posteriors:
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
        ev, decision = self.what_if_evaluator, self.settings.decision
        if ev is None or len(decision) != 2 or not set(decision) <= set(ev.parameters):
            return {}
        hri, autonomous = self.settings.decision
        learned_abort = 1.0 - point[hri] - point[autonomous]
        e = min(1.0, max(self.settings.min_abort, learned_abort))
        choices = {"hri": (1.0 - e, 0.0), "autonomous": (0.0, 1.0 - e)}
        out: dict[str, float] = {}
        snag = math.nan
        for choice, (p_hri, p_autonomous) in choices.items():
            values = ev.evaluate({**point, hri: p_hri, autonomous: p_autonomous})
            snag = values["snag"]
            per_snag = values["mitigation"] / snag if snag else math.nan
            if math.isfinite(per_snag):
                out[f"mitigation_success_{choice}"] = per_snag
        out["snag_probability"] = snag
        out["abort_share"] = e
        return out


def settings_from(section: Any, decision: tuple[str, str]) -> VerifierSettings:
    """The [verifier] config section and the instance's decision parameters as settings (kept apart
    so tests need no config)."""
    return VerifierSettings(samples=section.confidence_samples, seed=section.seed,
                            min_abort=section.min_abort, fixed=dict(section.fixed),
                            defer_confidence=section.defer_confidence, decision=decision)

