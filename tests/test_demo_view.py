"""``radrv demo``'s live panel and closing tables, per speed mode, on hand-made messages."""

from __future__ import annotations

import re

from radrv.cli.demo import Watcher, live_lines, summary_lines
from radrv.runtime import keys
from radrv.runtime.messages import BranchPosterior, Estimate, ModeBelief, Verdict, VerdictSet

S0 = {"nominal": (8.0, 3.0, 1.0), "compliant": (9.0, 1.0, 0.5)}  # s0's posterior per mode
COUNTS = {"nominal": 12, "compliant": 3}  # s0's observations per mode (s6's are shared)
PARAMS = {"nominal": {"P2": 0.25, "P9": 0.65, "P7": 0.6}, "compliant": {"P2": 0.08, "P9": 0.9, "P7": 0.6}}


def estimate(seq: int) -> Estimate:
    return Estimate(robot="r1", stamp_ns=seq, seq=seq, modes=tuple(
        ModeBelief(mode=mode, params=PARAMS[mode], observations={"s0": COUNTS[mode], "s6": 2},
                   posteriors=(BranchPosterior(state=0, targets=(0, 1, 2), params=("P9", "P2", ""),
                                               alpha=S0[mode]),
                               BranchPosterior(state=6, targets=(7, 6), params=("P7", ""), alpha=(3.0, 2.0))))
        for mode in ("nominal", "compliant")))


def verdicts(seq: int, pending: bool) -> VerdictSet:
    def h1(mode: str, value: float, confidence: float) -> Verdict:
        return Verdict(name="H1", text="P<=0.1 [ s!=9 U s=8 ]", value=value, mode=mode, bound_op="<=",
                       bound=0.1, satisfied=value <= 0.1, margin=0.1 - value,
                       confidence=None if pending else confidence)

    def h4(mode: str, value: float) -> Verdict:
        return Verdict(name="H4", text="R=? [ F s=7 ]", value=value, mode=mode)

    what_if = {"mitigation_success_hri": 0.9, "mitigation_success_autonomous": 0.7, "abort_share": 0.05}
    if not pending:
        what_if |= {"confidence_hri": 0.97, "confidence_autonomous": 0.4}
    return VerdictSet(robot="r1", stamp_ns=seq, estimate_seq=seq, confidence_pending=pending, what_if=what_if,
                      verdicts=(h1("nominal", 0.13, 0.2), h4("nominal", 1.5),
                                h1("compliant", 0.03, 0.99), h4("compliant", 2.5)))


def watched() -> Watcher:
    w = Watcher()
    for seq in (1, 2):
        w.add("r1", keys.ESTIMATE, estimate(seq))
        w.add("r1", keys.VERDICT, verdicts(seq, pending=True))
        w.add("r1", keys.VERDICT, verdicts(seq, pending=False))
    return w


def test_the_live_panel_shows_each_mode_s_estimate_and_verdicts() -> None:
    lines = live_lines(watched(), 3, 1.0)
    assert "  estimate #2 nominal:   P2=0.25  P7=0.60  P9=0.65" in lines
    assert "  estimate #2 compliant: P2=0.08  P7=0.60  P9=0.90" in lines
    assert "  verdicts nominal:   H1 0.130✗ (P 0.20)  H4 1.500" in lines
    assert "  verdicts compliant: H1 0.030✓ (P 0.99)  H4 2.500" in lines
    assert "  at a snag: hri 0.900 (P 0.97)  autonomous 0.700 (P 0.40)" in lines


def test_the_summary_sets_each_mode_s_estimate_against_the_truth_at_its_speed() -> None:
    w = watched()
    truth, compliant = {"P2": 0.3, "P9": 0.6, "P7": 0.55}, {"P2": 0.075, "P9": 0.9, "P7": 0.55}
    text = "\n".join(summary_lines(w, truth, compliant))
    # param, nominal estimate, truth at nominal speed, compliant estimate, truth at compliant speed, counts
    rows = {m[1]: m.groups()[1:] for m in re.finditer(r"^(P\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$",
                                                       text, re.M)}
    assert rows == {"P2": ("0.250", "0.300", "0.080", "0.075", "12/3"),
                    "P7": ("0.600", "0.550", "0.600", "0.550", "2"),
                    "P9": ("0.650", "0.600", "0.900", "0.900", "12/3")}
    # the verdict history per mode, of the complete sets only: checks, held, violated, first, last, P
    after = text.split("verdicts at nominal speed:")[1]
    nominal, compliant_part = after.split("verdicts at compliant speed:")
    assert re.search(r"^H1\s+2\s+0\s+2\s+0\.130\s+0\.130\s+0\.20$", nominal, re.M)
    assert re.search(r"^H1\s+2\s+2\s+0\s+0\.030\s+0\.030\s+0\.99$", compliant_part, re.M)
    assert re.search(r"^H4\s+2\s+-\s+-\s+2\.500\s+2\.500\s+-$", compliant_part, re.M)
