"""The adapter: verdicts and events in, commands for the low-level controller out.

The paper's adaptation mechanism, deciding by the rule of ``rule.py``: a standing command
(``continue`` at nominal speed, or ``compliant``) re-sent every ``reissue_s`` so it never goes stale
while the adapter lives; it is ``continue`` while the nominal mode's guards hold with posterior
probability at least ``1 - delta``, else compliant. When the controller stops at a snag and waits
(mode ``mitigation``), the adapter aborts if a bound is severely violated at the speed it would go
on at (``abort_margins``), else chooses the viable mitigation with the higher what-if success, or
aborts when neither is viable. Aborting at the decision is a branch of the model (s4 -> s8);
aborting in the middle of dressing is not, and would leave no evidence to lift the next attempt's
verdict (every attempt aborted at its start), so the adapter never does. Compliant mode is held at
least ``min_dwell_s``; the mitigation choice only changes for an advantage of ``choice_margin``.
Every command's reason names the per-mode values and confidences it compared. Time is the message
stamps' (and tick's), so the same inputs give the same commands.

Policies: ``adaptive`` (the above), ``fixed`` (always continue at nominal speed, always autonomous
recovery: the baseline), ``compliant`` (always compliant, always autonomous recovery), ``none`` (no
commands: the controller is on its own).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import msgspec
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection
from radrv.runtime.messages import (
    MITIGATIONS,
    SPEED_MODES,
    Command,
    CommandAction,
    ControllerState,
    Message,
    TaggedEvent,
    Verdict,
    VerdictSet,
)
from radrv.runtime.processor import Output, Processor, Topic
from radrv.services.adapter.rule import (
    ModeJudgement,
    choose_mitigation,
    choose_mode,
    holds_now,
    judge,
    margin_of,
)

_DISCOMFORT = ("discomfort", "pain")
_CONTAINERS = (dict, list)  # the state's mutable parts: copied one level deep (their items are values)


class Decision(NamedTuple):
    action: CommandAction
    reason: str
    property: str = ""
    value: float | None = None
    bound: float | None = None

    def __deepcopy__(self, memo: dict[int, Any]) -> Decision:
        """A value: a deep copy of the adapter (``replay --check`` tries histories on copies) shares it."""
        return self


def describe(v: Verdict, margin: float) -> str:
    state = "holds" if margin >= 0 else "violated"
    return f"{v.name} {state}: value {v.value:.4g}, bound {v.bound_op} {v.bound:.4g} (margin {margin:+.4g})"


class AdapterLogic(Processor):
    """Processor: VerdictSet, TaggedEvent and ControllerState in; Command out."""

    name = "adapter"
    inputs: tuple[Topic, ...] = (keys.VERDICT, keys.EVENT, keys.CONTROLLER_STATE)
    tick_period_s = 0.1
    watches = ("observer", "estimator", "verifier")  # what the verdicts come from

    def __init__(self, robot: str, config: AdapterSection) -> None:
        self.robot = keys.check_robot_id(robot)
        self.config = config
        self.stale_after_s = config.stale_after_s
        self._reissue_ns = round(config.reissue_s * 1e9)
        self._dwell_ns = round(config.min_dwell_s * 1e9)
        self.now_ns = 0
        self.cause_ns = 0  # stamp of what is being handled: a command carries its cause's stamp
        self.seq = 0
        self.standing: Decision | None = None
        self.last_issue_ns: int | None = None
        # per speed mode, the guarded verdicts last received and which of them hold (``rule.holds_now``)
        self.verdicts: dict[str, dict[str, Verdict]] = {mode: {} for mode in SPEED_MODES}
        self.holding: dict[str, dict[str, bool]] = {mode: {} for mode in SPEED_MODES}
        self.what_if: dict[str, float] = {}
        self.compliant_since: int | None = None
        self.discomfort_until = -1
        self.controller_mode = ""
        self.last_choice: CommandAction = config.default_mitigation
        self.hri_failures = 0  # requests the user could not answer, in the current snag
        self.fast_seq = -1  # the estimate of the latest fast (pending) verdict set
        self.history: list[Decision] = []  # every distinct decision, for the service's state query
        self.lost: dict[str, int] = {}  # watched services lost, since when
        self.lost_why: dict[str, str] = {}  # and how: their liveliness, or stale
        self.note = ""  # said in the reasons while the dwell after a dependency's return lasts
        self._verdicts_seen = 0  # changes whenever verdicts or holding do
        self._wanted_memo: tuple[tuple[int, bool], Decision] | None = None
        self._dwelling_memo: tuple[Decision, str, Decision] | None = None  # (wanted, note, dwelling)

    def __deepcopy__(self, memo: dict[int, Any]) -> AdapterLogic:
        """Its state is values (numbers, strings, frozen messages, decisions) and dicts and lists of
        them: a copy copies each container once (``replay --check`` copies the adapter before every
        input it hands over; the generic deep copy, element by element, took five times as long)."""
        new = object.__new__(type(self))
        new.__dict__.update({name: value.copy() if type(value) in _CONTAINERS else value
                             for name, value in vars(self).items()})
        new.verdicts = {mode: dict(v) for mode, v in self.verdicts.items()}
        new.holding = {mode: dict(h) for mode, h in self.holding.items()}
        return new

    # -- inputs ------------------------------------------------------------------------------------
    def handle(self, topic: Topic, msg: Message) -> list[Output]:
        if self.config.policy == "none":
            return []
        self.now_ns = max(self.now_ns, msg.stamp_ns)
        self.cause_ns = msg.stamp_ns
        if isinstance(msg, VerdictSet):
            return self._verdicts(msg)
        if isinstance(msg, ControllerState):
            return self._controller(msg)
        if isinstance(msg, TaggedEvent):
            if msg.kind in _DISCOMFORT and self.config.policy == "adaptive":
                self.discomfort_until = msg.stamp_ns + round(self.config.discomfort_hold_s * 1e9)
                return self._update_standing()
            return []
        raise ValueError(f"adapter: unexpected message on {'/'.join(topic)}")

    def tick(self, now_ns: int) -> list[Output]:
        if self.config.policy == "none":
            return []
        self.now_ns = self.cause_ns = max(self.now_ns, now_ns)
        out = self._update_standing()
        if not out and self.standing is not None and self.last_issue_ns is not None and \
                self.now_ns - self.last_issue_ns >= self._reissue_ns:
            out = [self._command(self.standing)]
        return out

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        """A lost (or stale) observer, estimator or verifier means verdicts that no longer describe
        the robot: compliant at once, a controlled stop if the loss lasts; back, compliant for the
        dwell."""
        if self.config.policy != "adaptive":
            return []
        self.now_ns = self.cause_ns = max(self.now_ns, now_ns)
        if not alive:
            self.lost.setdefault(service, self.now_ns)
            self.lost_why.setdefault(service, why)
            return self._update_standing()
        self.lost_why.pop(service, None)
        since = self.lost.pop(service, None)
        if since is None:
            return []  # seen for the first time: nothing was lost
        self.note = f"{service} back after {(self.now_ns - since) / 1e9:.1f} s; "
        self.compliant_since = self.now_ns  # the dwell counts from the return
        return self._update_standing()

    def _verdicts(self, vs: VerdictSet) -> list[Output]:
        # Fast sets come in estimate order; a complete set can come after the next estimate's fast
        # set, and is then stale: like a fast set, it may take a mode away, never grant one.
        stale = not vs.confidence_pending and vs.estimate_seq < self.fast_seq
        if vs.confidence_pending:
            self.fast_seq = vs.estimate_seq
        if not stale:
            confidences = {k: v for k, v in self.what_if.items() if k.startswith("confidence_")}
            # a fast set's what-if has values only: the last known confidences stand until its own come
            self.what_if = {**confidences, **vs.what_if} if vs.confidence_pending else dict(vs.what_if)
        if self.config.policy != "adaptive":
            return []
        self._verdicts_seen += 1
        pending = vs.confidence_pending or stale
        for mode in SPEED_MODES:
            at, holding = vs.at(mode), self.holding[mode]
            for name in self._guards(at):
                v = at.get(name)
                if v is None:
                    holding.pop(name, None)
                    self.verdicts[mode].pop(name, None)
                    continue
                if stale:  # its confidence is no news; only a violation of its point value counts
                    v = msgspec.structs.replace(v, confidence=None)
                holding[name] = holds_now(v, self.config.delta, holding.get(name), pending)
                if not stale:
                    self.verdicts[mode][name] = v
        return self._update_standing()

    def _guards(self, at: dict[str, Verdict]) -> list[str]:
        """The guarded properties: ``[adapter] guard``, or every bounded one."""
        return list(self.config.guard) or [n for n, v in at.items() if v.bound_op and v.bound is not None]

    def _controller(self, st: ControllerState) -> list[Output]:
        entering = st.mode == "mitigation" and self.controller_mode != "mitigation"
        if entering and self.controller_mode == "hri":
            self.hri_failures += 1
        elif st.mode in ("nominal", "compliant", "abort", "home"):
            self.hri_failures = 0
        self.controller_mode = st.mode
        return [self._command(self._mitigation())] if entering else []

    # -- decisions ---------------------------------------------------------------------------------
    def _judgements(self) -> list[ModeJudgement]:
        return [judge(mode, self.verdicts[mode], self.config.guard, self.holding[mode])
                for mode in SPEED_MODES]

    def _severe(self, mode: str) -> Decision | None:
        """A guard violated beyond its abort margin at ``mode``, the speed the robot would go on at."""
        for name, limit in sorted(self.config.abort_margins.items()):
            v = self.verdicts[mode].get(name)
            margin = None if v is None else margin_of(v)
            if v is not None and margin is not None and margin < -limit:
                return Decision("abort", f"snag, and severe at {mode} speed: {describe(v, margin)}, "
                                f"beyond the abort margin {limit:g}: abort rather than mitigate",
                                v.name, v.value, v.bound)
        return None

    def _wanted(self) -> Decision:
        """The standing command the current verdicts and events call for (before the dwell rule).
        Without a lost service it depends on the verdicts and on whether discomfort was reported
        lately, and nothing else: decided again only when one of those changed (every tick asks)."""
        if self.lost:
            return self._decide()
        key = (self._verdicts_seen, self.now_ns < self.discomfort_until)
        if self._wanted_memo is None or self._wanted_memo[0] != key:
            self._wanted_memo = key, self._decide()
        return self._wanted_memo[1]

    def _decide(self) -> Decision:
        cfg = self.config
        if cfg.policy == "fixed":
            return Decision("continue", "fixed policy: always continue at nominal speed")
        if cfg.policy == "compliant":
            return Decision("compliant", "compliant policy: always compliant")
        if self.lost:
            lost = ", ".join(f"{s} lost ({self.lost_why.get(s, 'liveliness')})" for s in sorted(self.lost))
            lasted = (self.now_ns - min(self.lost.values())) / 1e9
            if lasted >= cfg.dependency_stop_s:
                return Decision("abort", f"{lost} for {lasted:.1f} s: controlled stop, held until it is back")
            return Decision("compliant", f"{lost} {lasted:.1f} s ago: the verdicts no longer describe the "
                            f"robot; a controlled stop after {cfg.dependency_stop_s:g} s")
        if not any(self.verdicts.values()):
            return Decision("compliant", "no verdict yet: compliant until the first verification")
        judgements = self._judgements()
        chosen = choose_mode(judgements)
        compared = "; ".join(j.describe(cfg.delta) for j in judgements)
        if chosen.mode != SPEED_MODES[0] or not chosen.holds:
            first = judgements[0]
            why = (first.failing or first.guards or (None,))[0]
            safest = "" if chosen.holds else "no mode meets its guards, the safest: "
            return self._decision("compliant", f"{safest}compliant ({compared})", why)
        if self.now_ns < self.discomfort_until:
            return Decision("compliant",
                            f"user reported discomfort: compliant for {cfg.discomfort_hold_s:g} s "
                            f"({compared})")
        return self._decision("continue", f"nominal ({compared})", (chosen.guards or (None,))[0])

    @staticmethod
    def _decision(action: CommandAction, reason: str, v: Verdict | None) -> Decision:
        if v is None:
            return Decision(action, reason)
        return Decision(action, reason, v.name, v.value, v.bound)

    def _run_mode(self) -> str:
        """The speed the robot would go on at after a snag: the one the verdicts call for."""
        return choose_mode(self._judgements()).mode if any(self.verdicts.values()) else SPEED_MODES[-1]

    def _update_standing(self) -> list[Output]:
        wanted = self._wanted()
        current = self.standing
        if current is not None and wanted.action == "continue" and current.action == "compliant" and \
                self.compliant_since is not None and \
                self.now_ns - self.compliant_since < self._dwell_ns:
            self.standing = self._dwelling(wanted)  # the re-sent command says so
            return []
        if current is not None and current.action == "abort" and wanted.action == "continue" and \
                self.compliant_since is not None:  # back from a controlled stop: compliant first
            wanted = self._dwelling(wanted)
        if wanted.action == "continue":
            self.note = ""
        if current is not None and wanted.action == current.action:
            self.standing = wanted  # same command, fresher reason; re-sent by tick
            return []
        if wanted.action == "compliant":
            self.compliant_since = self.now_ns
        self.standing = wanted
        return [self._command(wanted)]

    def _dwelling(self, wanted: Decision) -> Decision:
        """Compliant for the minimum dwell time, then ``wanted`` (the same one tick after tick)."""
        memo = self._dwelling_memo
        if memo is None or memo[0] is not wanted or memo[1] != self.note:
            memo = self._dwelling_memo = wanted, self.note, Decision(
                "compliant", f"{self.note}staying compliant for the minimum {self.config.min_dwell_s:g} s, "
                f"then: {wanted.reason}", wanted.property, wanted.value, wanted.bound)
        return memo[2]

    def _mitigation(self) -> Decision:
        cfg = self.config
        if cfg.policy in ("fixed", "compliant"):
            return Decision("autonomous", f"{cfg.policy} policy: always autonomous recovery")
        if self.lost:
            return Decision(cfg.default_mitigation, f"snag: {', '.join(sorted(self.lost))} lost, no "
                            f"current what-if values: default {cfg.default_mitigation}")
        severe = self._severe(self._run_mode())
        if severe is not None:
            return severe
        # The what-if counts on asking again and again; a user who already failed here is not asked again.
        exhausted = self.hri_failures > cfg.hri_retries
        choice = choose_mitigation(self.what_if, cfg.delta, cfg.min_mitigation_success, self.last_choice,
                                   cfg.choice_margin, ("autonomous",) if exhausted else MITIGATIONS)
        if choice is None:
            return Decision(cfg.default_mitigation,
                            f"snag: no what-if values yet, default {cfg.default_mitigation}")
        if choice.action != "abort" and not exhausted:
            self.last_choice = choice.action
        reason = choice.reason
        if exhausted:
            reason = reason.replace("snag: ", f"snag: the user could not help {self.hri_failures} times; ", 1)
        return Decision(choice.action, reason, choice.property, choice.value, choice.bound)

    # -- output ------------------------------------------------------------------------------------
    def _set_point(self) -> tuple[float, float]:
        cfg = self.config
        if self.standing is not None and self.standing.action == "continue":
            return cfg.nominal_speed, cfg.nominal_force_n
        return cfg.compliant_speed, cfg.compliant_force_n

    def _command(self, d: Decision) -> Output:
        speed, force = self._set_point()
        msg = Command(robot=self.robot, stamp_ns=self.cause_ns, seq=self.seq, action=d.action,
                      speed_scale=speed, force_limit_n=force, valid_for_s=self.config.valid_for_s,
                      reason=d.reason, property=d.property, value=d.value, bound=d.bound)
        self.seq += 1
        self.last_issue_ns = self.now_ns
        if not self.history or self.history[-1] != d:
            self.history.append(d)
            del self.history[:-50]
        return keys.COMMAND, msg

    def restore(self, snap: dict[str, Any]) -> None:
        """Resume the sequence, the hysteresis and the standing decision (compliant if none)."""
        standing = snap["standing"]
        self.seq, self.now_ns = int(snap["seq"]), int(snap["now_ns"])
        self.standing = None if standing is None else Decision(**standing)
        self.holding = {mode: {str(k): bool(v) for k, v in snap["holding"].get(mode, {}).items()}
                        for mode in SPEED_MODES}
        self.what_if = {str(k): float(v) for k, v in snap["what_if"].items()}
        self.controller_mode = str(snap["controller_mode"])
        self.compliant_since = None if snap["compliant_since"] is None else int(snap["compliant_since"])
        self.discomfort_until, self.hri_failures = int(snap["discomfort_until"]), int(snap["hri_failures"])
        self.last_choice = snap["last_choice"]
        self.fast_seq = int(snap.get("fast_seq", -1))
        self.last_issue_ns = None if snap["last_issue_ns"] is None else int(snap["last_issue_ns"])
        self.verdicts = {mode: {name: msgspec.convert(v, Verdict)
                                for name, v in snap["verdicts"].get(mode, {}).items()}
                         for mode in SPEED_MODES}
        self._verdicts_seen += 1
        self.lost = {str(k): int(v) for k, v in snap["lost"].items()}
        self.lost_why = {str(k): str(v) for k, v in snap.get("lost_why", {}).items()}
        self.note = str(snap.get("note", ""))

    def snapshot(self) -> dict[str, Any]:
        return {"policy": self.config.policy, "seq": self.seq, "now_ns": self.now_ns,
                "compliant_since": self.compliant_since, "discomfort_until": self.discomfort_until,
                "hri_failures": self.hri_failures, "last_choice": self.last_choice,
                "last_issue_ns": self.last_issue_ns, "fast_seq": self.fast_seq,
                "verdicts": {mode: {name: msgspec.to_builtins(v) for name, v in at.items()}
                             for mode, at in self.verdicts.items()},
                "standing": None if self.standing is None else self.standing._asdict(),
                "holding": {mode: dict(h) for mode, h in self.holding.items()}, "what_if": dict(self.what_if),
                "controller_mode": self.controller_mode, "lost": dict(self.lost),
                "lost_why": dict(self.lost_why), "note": self.note,
                "recent": [d._asdict() for d in self.history[-10:]]}
