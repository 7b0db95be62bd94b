"""The adaptive decision rule, as pure functions of the verdicts: which speed, and what at a snag.

The robot dresses at the fastest speed mode whose guards all hold with posterior probability at least
``1 - delta``; when none does, at the safest. A guard's posterior probability is the verifier's
``confidence`` (the share of posterior draws for which its bound holds). The fast set for an
estimate comes before its confidences: it can only take a mode away (its point value violates a
guard), never grant one, so the robot never dresses at a speed whose latest known posterior
probability of a guard violation exceeds ``delta``. A verifier that draws no samples sends
verdicts without confidences and without ``confidence_pending``: their point values decide.

At a snag, each mitigation (HRI, autonomous recovery) is *viable* when the posterior probability that
its success reaches the abort margin is at least ``1 - delta`` (without confidences, when its value
does); the viable one with the higher value is chosen, and with none viable the attempt is aborted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from radrv.runtime.messages import MITIGATIONS, SPEED_MODES, CommandAction, SpeedMode, Verdict


def margin_of(v: Verdict) -> float | None:
    """Distance to the bound, positive when satisfied: the verifier's, or computed from value and bound."""
    if v.margin is not None:
        return v.margin
    if v.value is None or v.bound is None or not v.bound_op:
        return None
    return v.bound - v.value if v.bound_op in ("<", "<=") else v.value - v.bound


def holds_now(v: Verdict, delta: float, before: bool | None, pending: bool) -> bool:
    """Whether guard ``v`` counts as holding: by its confidence when it has one, by its point value
    when the verifier computes none; a pending set's verdict only takes a holding guard away."""
    if v.confidence is not None:
        return v.confidence >= 1.0 - delta
    margin = margin_of(v)
    if margin is None or margin < 0:
        return False
    return bool(before) if pending else True


@dataclass(frozen=True)
class ModeJudgement:
    """One speed mode's guards: whether all hold, and what they read."""

    mode: SpeedMode
    holds: bool
    guards: tuple[Verdict, ...]  # the guarded verdicts at this mode, tightest first
    failing: tuple[Verdict, ...]  # those that do not hold
    missing: tuple[str, ...]  # guards the verifier sent no bounded verdict for

    def describe(self, delta: float) -> str:
        """``nominal: H1 0.031 <= 0.1 (P 0.99), H3 0.41 <= 0.3 (P 0.62)``, failing ones first."""
        parts = [_reading(v) for v in (*self.failing, *(v for v in self.guards if v not in self.failing))]
        parts += [f"{name} not verified" for name in self.missing]
        certain = any(v.confidence is not None for v in self.guards)
        verdict = ("fails" if not self.holds else f"meets P >= {1 - delta:g}" if certain
                   else "meets its bounds")  # no posterior was drawn: the point values decided
        return f"{self.mode} {verdict}: {', '.join(parts) or 'no guard'}"


def _reading(v: Verdict) -> str:
    value = "inf" if v.value is None else f"{v.value:.3g}"
    confidence = "" if v.confidence is None else f" (P {v.confidence:.2f})"
    return f"{v.name} {value} {v.bound_op} {v.bound:.3g}{confidence}"


def judge(mode: SpeedMode, verdicts: Mapping[str, Verdict], guards: Sequence[str],
          holding: Mapping[str, bool]) -> ModeJudgement:
    """``mode``'s guards from its verdicts, given which of them hold (``holding``, by name)."""
    names = list(guards) or [n for n, v in verdicts.items() if v.bound_op and v.bound is not None]
    present = [verdicts[n] for n in names if n in verdicts and verdicts[n].bound is not None]
    missing = tuple(n for n in names if n not in verdicts or verdicts[n].bound is None)
    order = sorted(present, key=lambda v: (_tightness(v), v.name))
    failing = tuple(v for v in order if not holding.get(v.name, False))
    return ModeJudgement(mode, not failing and not missing and bool(names), tuple(order), failing, missing)


def _tightness(v: Verdict) -> float:
    """Smaller is tighter: the confidence when known, else the margin."""
    if v.confidence is not None:
        return v.confidence
    m = margin_of(v)
    return float("inf") if m is None else m


def choose_mode(judgements: Sequence[ModeJudgement]) -> ModeJudgement:
    """The fastest mode whose guards hold, else the safest (the judgements in ``SPEED_MODES`` order)."""
    assert [j.mode for j in judgements] == list(SPEED_MODES)
    return next((j for j in judgements if j.holds), judgements[-1])


@dataclass(frozen=True)
class MitigationChoice:
    action: CommandAction  # "hri", "autonomous" or "abort"
    reason: str
    property: str
    value: float | None
    bound: float | None


def choose_mitigation(what_if: Mapping[str, float], delta: float, floor: float, keep: CommandAction,
                      choice_margin: float,
                      allowed: Sequence[CommandAction] = MITIGATIONS) -> MitigationChoice | None:
    """The viable mitigation of ``allowed`` with the higher success (switching from ``keep`` only for
    more than ``choice_margin``), or abort when none is viable; ``None`` without what-if values."""
    values = {o: what_if.get(f"mitigation_success_{o}") for o in MITIGATIONS}
    if any(v is None for v in values.values()):
        return None
    confidence = {o: what_if.get(f"confidence_{o}") for o in MITIGATIONS}

    def viable(o: CommandAction) -> bool:
        c, v = confidence[o], values[o]
        return c >= 1.0 - delta if c is not None else v is not None and v >= floor

    def reading(o: CommandAction) -> str:
        c = confidence[o]
        return f"{o} {values[o]:.3g}" + ("" if c is None else f" (P >= {floor:g}: {c:.2f})")

    compared = ", ".join(reading(o) for o in MITIGATIONS)
    candidates = [o for o in allowed if viable(o)]
    if not candidates:
        best = max(allowed, key=lambda o: (values[o], o == keep))
        certainty = "" if all(confidence[o] is None for o in allowed) else f" with P >= {1 - delta:g}"
        left = " left" if len(allowed) < len(MITIGATIONS) else ""
        reason = f"snag: no mitigation{left} reaches {floor:g}{certainty} ({compared}): abort"
        return MitigationChoice("abort", reason, f"mitigation_success_{best}", values[best], floor)
    chosen = keep if keep in candidates else candidates[0]
    for other in candidates:
        if (values[other] or 0.0) > (values[chosen] or 0.0) + choice_margin:
            chosen = other
    rival = "autonomous" if chosen == "hri" else "hri"
    return MitigationChoice(chosen, f"snag: {chosen} ({compared})", f"mitigation_success_{chosen}",
                            values[chosen], values[rival])
