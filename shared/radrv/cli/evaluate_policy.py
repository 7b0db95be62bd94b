"""``radrv evaluate``: the closed loop in-process, many sessions, one policy; rates with 95% intervals.

The same logic as the running services (controller + world, observer, estimator, verifier, adapter),
built by ``radrv.services.pipeline`` and driven by its ``ClosedLoop`` in virtual time: no network, no clock,
deterministic for a seed. Force samples default to 50 Hz here (100 Hz live) because the loop's cost
is per sample and the thresholds' dwell times are several samples long at 50 Hz; ``--rate`` changes
it. The verifier draws its Monte Carlo confidences only for the adaptive policy (the one that reads
them), and computes no gradients (no decision reads them).

A session is ``--episodes`` dressing attempts (default: the scenario's) with one learner that starts
from the priors; the rates are shares of attempts, their intervals taken over sessions (each
session's share is one sample: attempts within a session are not independent), normal
approximation, clipped to [0, 1]. With ``--user ID`` the sessions are all one person's, in order:
each learner starts from the previous session's final beliefs (the first from the person's file,
``[estimator] users_dir``, if there is one: only read), so they run one after the other.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import Any

from radrv.services.pipeline import Pipeline

POLICIES = ("adaptive", "fixed", "compliant", "oracle", "none")
DEFAULT_RATE_HZ = 50.0
_Z95 = 1.959963984540054


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("--scenario", default="snag_prone",
                        help="shipped scenario (nominal, snag_prone, drifting, unhelpful_user) or a "
                        "TOML file (default snag_prone)")
    parser.add_argument("--sessions", type=int, default=20, metavar="N",
                        help="sessions to run (default 20)")
    parser.add_argument("--policy", choices=POLICIES, default="adaptive",
                        help="adapter policy (default adaptive): fixed always nominal, compliant always "
                        "compliant, oracle the adaptive rule at the world's hidden truth, none no commands")
    parser.add_argument("--no-abort", action="store_true",
                        help="the adaptive policy without its aborts on severe violations "
                        "([adapter] abort_margins = {})")
    parser.add_argument("--compare", action="store_true",
                        help="run the policy comparison instead of one policy: fixed, compliant, adaptive, "
                        "paper-guard, oracle (same sessions, same seeds), one row each")
    parser.add_argument("--seed", type=int, default=0, metavar="K",
                        help="session i uses world seed K+i (default 0)")
    parser.add_argument("--episodes", type=int, default=None, metavar="E",
                        help="dressing attempts per session (default: the scenario's)")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                        help=f"force samples per simulated second (default {DEFAULT_RATE_HZ:g})")
    parser.add_argument("--config", metavar="FILE",
                        help="TOML configuration overriding the defaults, or a shipped preset (paper-guard)")
    parser.add_argument("--calibration", action="store_true",
                        help="compare the world's per-attempt frequencies with the model's predictions at "
                        "the hidden truth and at the final estimates (with --policy fixed or none)")
    parser.add_argument("--attempts", type=int, default=2000, metavar="N",
                        help="with --calibration: dressing attempts to run at least (default 2000)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="sessions run on N processes at once (default: every available core); the "
                        "results are the same for any N")
    parser.add_argument("--user", metavar="ID",
                        help="the sessions are this person's, in order: each starts from the last one's "
                        "final beliefs, the first from [estimator] users_dir/ID.json if it exists (read, "
                        "never written); one worker")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def mean_ci(samples: Sequence[float], clip: bool) -> tuple[float, list[float] | None]:
    """Mean and 95% normal interval over ``samples`` (None for fewer than two)."""
    n = len(samples)
    mean = sum(samples) / n
    if n < 2:
        return mean, None
    sd = math.sqrt(sum((x - mean) ** 2 for x in samples) / (n - 1))
    lo, hi = mean - _Z95 * sd / math.sqrt(n), mean + _Z95 * sd / math.sqrt(n)
    if clip:
        lo, hi = max(0.0, lo), min(1.0, hi)
    return mean, [lo, hi]


def evaluate(pipeline: Pipeline, sessions: int, seed: int, episodes: int, workers: int = 1,
             person: bool = False, beliefs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The summary ``--json`` prints: ``sessions`` closed loops of ``pipeline``, world seeds
    ``seed``, ``seed + 1``, ..., on ``workers`` processes, each scored against the oracle.
    ``person``: the sessions are one person's, run in order in this process, each learner going on
    from the previous one's final beliefs (the first from ``beliefs``, else the priors)."""
    from radrv.services.parallel import map_sessions

    def one(s: int) -> tuple[list[Any], Any]:
        loop = pipeline.closed_loop("eval", s, scored=True)
        return loop.run(episodes), loop.score()

    def chained() -> list[tuple[list[Any], Any]]:
        out, carried = [], beliefs
        for s in range(seed, seed + sessions):
            loop = pipeline.closed_loop("eval", s, scored=True, beliefs=carried)
            out.append((loop.run(episodes), loop.score()))
            carried = loop.estimator.snapshot()
        return out

    per_session: dict[str, list[float]] = {"completion": [], "abort": [], "escalation": [], "duration": [],
                                           "compliant": [], "agreement": [], "lag": []}
    unfinished = switched = 0
    if workers > 1 and not person:
        pipeline.prepare()
    results = chained() if person else map_sessions(one, range(seed, seed + sessions), workers)
    for records, score in results:
        unfinished += episodes - len(records)
        if score.dressing_s > 0:
            per_session["compliant"].append(score.compliant_s / score.dressing_s)
            per_session["agreement"].append(score.agreeing_s / score.dressing_s)
        if score.drift_lag_s is not None:
            per_session["lag"].append(score.drift_lag_s)
            switched += score.drift_switched
        if not records:
            continue
        n = len(records)
        per_session["completion"].append(sum(r.outcome == "complete" for r in records) / n)
        per_session["abort"].append(sum(r.outcome == "abort" for r in records) / n)
        per_session["escalation"].append(sum(r.escalated for r in records) / n)
        per_session["duration"].append(sum(r.end_s - r.start_s for r in records if r.end_s is not None) / n)
    cfg = pipeline.cfg
    policy = pipeline.options.policy or cfg.adapter.policy
    aborts = policy in ("adaptive", "oracle") and bool(cfg.adapter.abort_margins) and pipeline.options.abort
    out: dict[str, Any] = {"policy": policy,
                           "aborts_on_verdicts": aborts, "scenario": pipeline.scenario.name,
                           "sessions": sessions, "episodes_per_session": episodes,
                           "force_rate_hz": cfg.simulation.force_rate_hz, "seed": seed,
                           "unfinished_episodes": unfinished}
    rows = (("completion", "completion_rate", True), ("abort", "abort_rate", True),
            ("escalation", "escalation_rate", True), ("duration", "mean_duration_s", False),
            ("compliant", "compliant_fraction", True), ("agreement", "mode_agreement", True))
    if pipeline.scenario.drift:
        rows += (("lag", "drift_lag_s", False),)
        out["drift_switched"] = switched / len(per_session["lag"]) if per_session["lag"] else math.nan
    for key, name, clip in rows:
        out[name], out[f"{name}_ci95"] = mean_ci(per_session[key], clip=clip) if per_session[key] \
            else (math.nan, None)
    return out


def _row(label: str, value: float, ci: list[float] | None, fmt: str) -> str:
    interval = "" if ci is None else f"[{ci[0]:{fmt}}, {ci[1]:{fmt}}]"
    return f"{label:<28}{value:>9{fmt}}   {interval}"


def _calibration(pipeline: Pipeline, args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.services.calibration import calibrate

    if args.attempts < 1:
        raise RadrvError("--attempts must be at least 1")
    out = calibrate(pipeline, args.attempts, args.seed, args.workers)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"radrv evaluate --calibration: scenario {out['scenario']}, policy {out['policy']}, "
          f"{out['attempts']} attempts in {out['sessions']} sessions, seeds from {out['seed']}")
    print(f"{'quantity':<20}{'mode':<11}{'n':>6}{'observed':>10}  {'99% interval':<17}"
          f"{'at truth':>9}{'at estimates':>14}")
    for row in out["calibration"]:
        lo, hi = row["ci99"]
        inside = "" if lo <= row["predicted_truth"] <= hi else "  (truth outside)"
        observed = "-" if row["observed"] is None else f"{row['observed']:.4f}"
        print(f"{row['quantity']:<20}{row['mode']:<11}{row['n']:>6}{observed:>10}  [{lo:.4f}, {hi:.4f}]"
              f"{row['predicted_truth']:>9.4f}{row['predicted_estimate']:>14.4f}{inside}")
    return 0


# (label, policy, configuration preset on top of the user's): the comparison's rows
COMPARED = (("fixed", "fixed", None), ("compliant", "compliant", None), ("adaptive", "adaptive", None),
            ("paper-guard", "adaptive", "paper-guard"), ("oracle", "oracle", None))


def _interval(summary: dict[str, Any], key: str, fmt: str) -> str:
    ci = summary.get(f"{key}_ci95")
    return f"{summary[key]:{fmt}} [{ci[0]:{fmt}}, {ci[1]:{fmt}}]" if ci else f"{summary[key]:{fmt}}"


def _compare(pipeline_of: Any, args: argparse.Namespace, episodes: int) -> int:
    rows = []
    for label, policy, preset in COMPARED:
        pipeline = pipeline_of(policy, True, preset)
        rows.append((label, evaluate(pipeline, args.sessions, args.seed, episodes, args.workers,
                                     *_person(pipeline, args))))
    if args.json:
        whose = {} if args.user is None else {"user": args.user}
        print(json.dumps({"scenario": rows[0][1]["scenario"], **whose, "comparison": [
            {"label": label, **summary} for label, summary in rows]}))
        return 0
    drift = "drift_lag_s" in rows[0][1]
    whose = "" if args.user is None else f" of user {args.user}, in order,"
    print(f"radrv evaluate --compare: scenario {rows[0][1]['scenario']}, {args.sessions} sessions{whose} x "
          f"{episodes} attempts per policy, seeds {args.seed}..{args.seed + args.sessions - 1}; "
          "mean [95% CI over sessions]")
    keys = ("abort_rate", "escalation_rate", "completion_rate", "compliant_fraction", "mode_agreement")
    print(f"{'policy':<13}{'abort':<22}{'escalation':<22}{'completion':<22}{'compliant':<22}{'agreement':<22}"
          f"{'duration (s)':<20}{'drift lag (s)' if drift else ''}")
    for label, s in rows:
        rates = "".join(f"{_interval(s, key, '.3f'):<22}" for key in keys)
        lag = _interval(s, "drift_lag_s", ".1f") if drift else ""
        print(f"{label:<13}{rates}{_interval(s, 'mean_duration_s', '.1f'):<20}{lag}")
    return 0


def _person(pipeline: Pipeline, args: argparse.Namespace) -> tuple[bool, dict[str, Any] | None]:
    """``evaluate``'s ``person`` and ``beliefs`` for ``--user`` (the person's file read, if any)."""
    if args.user is None:
        return False, None
    return True, pipeline.user_beliefs(args.user)[1]


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.runtime.config import load_config
    from radrv.services.pipeline import Options

    if args.sessions < 1 or (args.episodes is not None and args.episodes < 1):
        raise RadrvError("--sessions and --episodes must be at least 1")
    if not args.rate > 0:
        raise RadrvError("--rate must be positive")
    if args.workers is None:
        from radrv.services.parallel import available_cores

        args.workers = available_cores()
    elif args.workers < 1:
        raise RadrvError("--workers must be at least 1")
    cfg = load_config(args.config)

    def pipeline_of(policy: str, abort: bool, preset: str | None = None) -> Pipeline:
        # only the adaptive policy reads the verifier's confidences (the oracle's are certain)
        # every row is scored against the same oracle: this configuration's, whatever its preset
        return Pipeline(load_config(args.config, preset) if preset else cfg,
                        Options(policy=policy, abort=abort, confidences=policy == "adaptive", gradients=False,
                                scenario=args.scenario, rate_hz=args.rate, scored_by=cfg.adapter))

    pipeline = pipeline_of(args.policy, not args.no_abort)
    if args.calibration:
        if args.user is not None:
            raise RadrvError("--calibration runs sessions of its own: not with --user")
        return _calibration(pipeline, args)
    episodes = args.episodes or pipeline.scenario.episodes
    if args.compare:
        return _compare(pipeline_of, args, episodes)
    summary = evaluate(pipeline, args.sessions, args.seed, episodes, args.workers, *_person(pipeline, args))
    if args.user is not None:
        summary["user"] = args.user
    if args.json:
        print(json.dumps(summary))
        return 0
    last_seed = args.seed + args.sessions - 1
    policy = f"{args.policy}{' without aborts' if args.policy == 'adaptive' and args.no_abort else ''}"
    whose = "" if args.user is None else f" of user {args.user}, in order,"
    print(f"radrv evaluate: scenario {summary['scenario']}, policy {policy}, {args.sessions} sessions{whose} "
          f"x {episodes} attempts, {args.rate:g} Hz force samples, seeds {args.seed}..{last_seed}")
    print(f"{'':<28}{'mean':>9}   95% CI (over sessions)")
    print(_row("completion rate", summary["completion_rate"], summary["completion_rate_ci95"], ".3f"))
    print(_row("abort rate", summary["abort_rate"], summary["abort_rate_ci95"], ".3f"))
    print(_row("undetected escalation rate", summary["escalation_rate"], summary["escalation_rate_ci95"],
               ".3f"))
    print(_row("mean duration (s)", summary["mean_duration_s"], summary["mean_duration_s_ci95"], ".1f"))
    print(_row("compliant fraction", summary["compliant_fraction"], summary["compliant_fraction_ci95"],
               ".3f"))
    print(_row("mode agreement (oracle)", summary["mode_agreement"], summary["mode_agreement_ci95"], ".3f"))
    if "drift_lag_s" in summary:
        print(_row("drift lag (s)", summary["drift_lag_s"], summary["drift_lag_s_ci95"], ".1f"))
    if summary["unfinished_episodes"]:
        print(f"note: {summary['unfinished_episodes']} attempts did not finish within the time cap")
    return 0
