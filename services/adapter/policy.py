"""The adapter: verdicts and events in, commands for the low-level controller out.

The paper's adaptation mechanism. A standing command (``continue`` or ``compliant``) is re-sent every
``reissue_s`` so it never goes stale while the adapter lives; a violated guard bound makes it
compliant (reduced speed and force). When the controller stops at a snag and waits (mode
``mitigation``), the adapter aborts if a bound is severely violated (``abort_margins``), else
compares the verifier's what-if values of mitigation success for "HRI now" and "autonomous now"
and picks the better, or aborts when neither is good enough. Aborting at the decision is a branch
of the model (s4 -> s8); aborting in the middle of dressing is not, and would leave no evidence
to lift the next attempt's verdict (every attempt aborted at its start), so the adapter never
does. Hysteresis: a guard trips below -enter_margin and clears above +leave_margin; compliant
mode is held at least ``min_dwell_s``; the mitigation choice only changes for an advantage of
``choice_margin``. Every command names the property, value and bound that caused it, and its
reason explains the command actually issued: a guard held by hysteresis says what value clears
it, a compliant mode held for its dwell says so. Time is the message stamps' (and
tick's), so the same inputs give the same commands.

Policies: ``adaptive`` (the above), ``fixed`` (always continue at nominal speed, always autonomous
recovery, never compliant: the baseline), ``none`` (no commands: the controller is on its own).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import msgspec
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection
from radrv.runtime.messages import (
    Command,
    CommandAction,
    ControllerState,
    Message,
    TaggedEvent,
    Verdict,
    VerdictSet,
)
from radrv.runtime.processor import Output, Processor, Topic

WHAT_IF_HRI = "mitigation_success_hri"
WHAT_IF_AUTONOMOUS = "mitigation_success_autonomous"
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


def margin_of(v: Verdict) -> float | None:
    """Distance to the bound, positive when satisfied: the verifier's, or computed from value and bound."""
    if v.margin is not None:
        return v.margin
    if v.value is None or v.bound is None or not v.bound_op:
        return None
    return v.bound - v.value if v.bound_op in ("<", "<=") else v.value - v.bound


def describe(v: Verdict, margin: float) -> str:
    state = "holds" if margin >= 0 else "violated"
    return f"{v.name} {state}: value {v.value:.4g}, bound {v.bound_op} {v.bound:.4g} (margin {margin:+.4g})"


def _at_margin(v: Verdict, margin: float, satisfied_side: bool) -> str:
    """``< 0.28``: the values beyond the one with this margin, on the satisfied or the violated side."""
    assert v.bound is not None
    upper = v.bound_op in ("<", "<=")
    op = "<" if upper == satisfied_side else ">"
    return f"{op} {v.bound - margin if upper else v.bound + margin:.4g}"


def describe_held(v: Verdict, margin: float, leave_margin: float) -> str:
    """A tripped guard whose bound holds again, but not yet by the leave margin: why still compliant."""
    return (f"staying compliant: {v.name} value {v.value:.4g} has not yet cleared the leave margin "
            f"(bound {v.bound_op} {v.bound:.4g}, needs {_at_margin(v, leave_margin, True)}; "
            f"margin {margin:+.4g})")


def describe_tolerated(v: Verdict, margin: float, enter_margin: float) -> str:
    """An untripped guard violated by less than the enter margin: why the robot continues anyway."""
    return (f"continuing: {v.name} value {v.value:.4g} violates bound {v.bound_op} {v.bound:.4g} by less "
            f"than the enter margin {enter_margin:g} (trips at {_at_margin(v, -enter_margin, False)}; "
            f"margin {margin:+.4g})")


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
        self.tripped: dict[str, bool] = {}
        self.verdicts: dict[str, Verdict] = {}
        self.what_if: dict[str, float] = {}
        self.compliant_since: int | None = None
        self.discomfort_until = -1
        self.controller_mode = ""
        self.last_choice: CommandAction = config.default_mitigation
        self.hri_failures = 0  # requests the user could not answer, in the current snag
        self.history: list[Decision] = []  # every distinct decision, for the service's state query
        self.lost: dict[str, int] = {}  # watched services lost, since when
        self.lost_why: dict[str, str] = {}  # and how: their liveliness, or stale
        self.note = ""  # said in the reasons while the dwell after a dependency's return lasts
        self._verdicts_seen = 0  # changes whenever verdicts or tripped do
        self._wanted_memo: tuple[tuple[int, bool], Decision] | None = None
        self._dwelling_memo: tuple[Decision, str, Decision] | None = None  # (wanted, note, dwelling)

    def __deepcopy__(self, memo: dict[int, Any]) -> AdapterLogic:
        """Its state is values (numbers, strings, frozen messages, decisions) and dicts and lists of
        them: a copy copies each container once (``replay --check`` copies the adapter before every
        input it hands over; the generic deep copy, element by element, took five times as long)."""
        new = object.__new__(type(self))
        new.__dict__.update({name: value.copy() if type(value) in _CONTAINERS else value
                             for name, value in vars(self).items()})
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
        self.what_if = dict(vs.what_if)
        if self.config.policy != "adaptive":
            return []
        cfg = self.config
        self._verdicts_seen += 1
        for v in vs.verdicts:
            self.verdicts[v.name] = v
            margin = margin_of(v)
            if margin is None or (cfg.guard and v.name not in cfg.guard):
                continue
            was = self.tripped.get(v.name, False)
            self.tripped[v.name] = margin <= cfg.leave_margin if was else margin < -cfg.enter_margin
        return self._update_standing()

    def _controller(self, st: ControllerState) -> list[Output]:
        entering = st.mode == "mitigation" and self.controller_mode != "mitigation"
        if entering and self.controller_mode == "hri":
            self.hri_failures += 1
        elif st.mode in ("nominal", "compliant", "abort", "home"):
            self.hri_failures = 0
        self.controller_mode = st.mode
        return [self._command(self._mitigation())] if entering else []

    # -- decisions ---------------------------------------------------------------------------------
    def _guard_margins(self) -> list[tuple[float, Verdict]]:
        out = []
        for name, v in self.verdicts.items():
            margin = margin_of(v)
            if margin is not None and name in self.tripped:
                out.append((margin, v))
        return sorted(out, key=lambda mv: (mv[0], mv[1].name))

    def _severe(self) -> Decision | None:
        for name, limit in sorted(self.config.abort_margins.items()):
            v = self.verdicts.get(name)
            margin = None if v is None else margin_of(v)
            if v is not None and margin is not None and margin < -limit:
                return Decision("abort", f"snag, and severe: {describe(v, margin)}, beyond the abort margin "
                                f"{limit:g}: abort rather than mitigate", v.name, v.value, v.bound)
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
        if self.lost:
            lost = ", ".join(f"{s} lost ({self.lost_why.get(s, 'liveliness')})" for s in sorted(self.lost))
            lasted = (self.now_ns - min(self.lost.values())) / 1e9
            if lasted >= cfg.dependency_stop_s:
                return Decision("abort", f"{lost} for {lasted:.1f} s: controlled stop, held until it is back")
            return Decision("compliant", f"{lost} {lasted:.1f} s ago: the verdicts no longer describe the "
                            f"robot; a controlled stop after {cfg.dependency_stop_s:g} s")
        violated = [(m, v) for m, v in self._guard_margins() if self.tripped[v.name]]
        if violated:
            m, v = violated[0]
            reason = describe(v, m) if m < 0 else describe_held(v, m, cfg.leave_margin)
            return Decision("compliant", reason, v.name, v.value, v.bound)
        if self.now_ns < self.discomfort_until:
            return Decision("compliant",
                            f"user reported discomfort: compliant for {cfg.discomfort_hold_s:g} s")
        margins = self._guard_margins()
        if not margins:
            return Decision("compliant", "no verdict yet: compliant until the first verification")
        m, v = margins[0]
        reason = f"all guarded bounds hold; tightest {describe(v, m)}" if m >= 0 else \
            describe_tolerated(v, m, cfg.enter_margin)
        return Decision("continue", reason, v.name, v.value, v.bound)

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
        if cfg.policy == "fixed":
            return Decision("autonomous", "fixed policy: always autonomous recovery")
        if self.lost:
            return Decision(cfg.default_mitigation, f"snag: {', '.join(sorted(self.lost))} lost, no "
                            f"current what-if values: default {cfg.default_mitigation}")
        severe = self._severe()
        if severe is not None:
            return severe
        hri, auto = self.what_if.get(WHAT_IF_HRI), self.what_if.get(WHAT_IF_AUTONOMOUS)
        if hri is None or auto is None:
            return Decision(cfg.default_mitigation,
                            f"snag: no what-if values yet, default {cfg.default_mitigation}")
        if max(hri, auto) < cfg.min_mitigation_success:
            return Decision("abort", f"snag: neither mitigation reaches {cfg.min_mitigation_success:g} "
                            f"({WHAT_IF_HRI} {hri:.4g}, {WHAT_IF_AUTONOMOUS} {auto:.4g})",
                            WHAT_IF_HRI if hri >= auto else WHAT_IF_AUTONOMOUS, max(hri, auto),
                            cfg.min_mitigation_success)
        values = {"hri": hri, "autonomous": auto}
        keep = self.last_choice
        other: CommandAction = "autonomous" if keep == "hri" else "hri"
        choice = other if values[other] > values[keep] + cfg.choice_margin else keep
        self.last_choice = choice
        if choice == "hri" and self.hri_failures > cfg.hri_retries:
            # The what-if counts on asking again and again; the user has already failed here.
            return Decision("autonomous", f"snag: the user could not help {self.hri_failures} times; "
                            f"{WHAT_IF_AUTONOMOUS} {auto:.4g} ({WHAT_IF_HRI} {hri:.4g})",
                            WHAT_IF_AUTONOMOUS, auto, hri)
        rival = "autonomous" if choice == "hri" else "hri"
        prop = WHAT_IF_HRI if choice == "hri" else WHAT_IF_AUTONOMOUS
        return Decision(choice, f"snag: {prop} {values[choice]:.4g} vs {rival} {values[rival]:.4g}",
                        prop, values[choice], values[rival])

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
        self.tripped = {str(k): bool(v) for k, v in snap["tripped"].items()}
        self.what_if = {str(k): float(v) for k, v in snap["what_if"].items()}
        self.controller_mode = str(snap["controller_mode"])
        self.compliant_since = None if snap["compliant_since"] is None else int(snap["compliant_since"])
        self.discomfort_until, self.hri_failures = int(snap["discomfort_until"]), int(snap["hri_failures"])
        self.last_choice = snap["last_choice"]
        self.last_issue_ns = None if snap["last_issue_ns"] is None else int(snap["last_issue_ns"])
        self.verdicts = {name: msgspec.convert(v, Verdict) for name, v in snap["verdicts"].items()}
        self._verdicts_seen += 1
        self.lost = {str(k): int(v) for k, v in snap["lost"].items()}
        self.lost_why = {str(k): str(v) for k, v in snap.get("lost_why", {}).items()}
        self.note = str(snap.get("note", ""))

    def snapshot(self) -> dict[str, Any]:
        return {"policy": self.config.policy, "seq": self.seq, "now_ns": self.now_ns,
                "compliant_since": self.compliant_since, "discomfort_until": self.discomfort_until,
                "hri_failures": self.hri_failures, "last_choice": self.last_choice,
                "last_issue_ns": self.last_issue_ns,
                "verdicts": {name: msgspec.to_builtins(v) for name, v in self.verdicts.items()},
                "standing": None if self.standing is None else self.standing._asdict(),
                "tripped": dict(self.tripped), "what_if": dict(self.what_if),
                "controller_mode": self.controller_mode, "lost": dict(self.lost),
                "lost_why": dict(self.lost_why), "note": self.note,
                "recent": [d._asdict() for d in self.history[-10:]]}
