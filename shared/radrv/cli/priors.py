"""``radrv priors``: population priors from recorded sessions, as an ``[estimator]`` section.

The fit is ``radrv.record.priors`` (empirical Bayes: pooled frequencies as the prior means, the
prior weight of each state by maximum marginal likelihood of the sessions' counts). The output is a
configuration file that ``--config`` accepts; the model instance (which step is evidence for which
parameter) is the configuration's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("recordings", nargs="+", metavar="SESSION.mcap", help="recorded sessions")
    parser.add_argument("-o", "--output", metavar="FILE", help="write the [estimator] section here (TOML); "
                        "without it, print it")
    parser.add_argument("--config", metavar="FILE", help="the configuration whose model instance the "
                        "transitions are read with, and whose priors stand for states never observed")
    parser.add_argument("--json", action="store_true", help="print the fit per state as JSON")


def run(args: argparse.Namespace) -> int:
    from radrv.errors import RadrvError
    from radrv.record.priors import estimator_section, learn
    from radrv.runtime.config import load_config
    from radrv.runtime.instance import instance_of, label

    cfg = load_config(args.config)
    instance = instance_of(cfg)
    fitted, sessions = learn([Path(p) for p in args.recordings], instance)
    section = estimator_section(fitted, instance, cfg.estimator.priors, cfg.estimator.c0)
    if args.json:
        print(json.dumps({"sessions": sessions, "estimator": section, "states": [
            {"state": label(p.state), "weight": p.weight, "sessions": p.sessions,
             "observations": p.observations,
             "means": {m or "every mode": list(v) for m, v in p.means.items()}}
            for p in fitted]}))
    text = _toml(section, sessions, len(args.recordings))
    if args.output:
        try:
            Path(args.output).write_text(text)
        except OSError as err:
            raise RadrvError(f"cannot write {args.output}: {err.strerror}") from err
        if not args.json:
            print(f"radrv priors: {sessions} sessions from {len(args.recordings)} recordings -> "
                  f"{args.output}")
    elif not args.json:
        print(text, end="")
    return 0


def _toml(section: dict[str, object], sessions: int, recordings: int) -> str:
    def value(v: object) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(float(v)) if isinstance(v, (int, float)) else json.dumps(v)

    lines = [f"# Population priors learnt by `radrv priors` from {sessions} sessions in {recordings} "
             "recordings (empirical Bayes).", "# Use: --config FILE.", "[estimator]"]
    lines += [f"{k} = {value(v)}" for k, v in section.items()]
    return "\n".join(lines) + "\n"
