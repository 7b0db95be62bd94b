"""``radrv report SESSION.mcap -o report.html``: a recorded session as pictures, one page per file."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from radrv.record.session import Progress
    from radrv.record.summary import TruthAt
    from radrv.runtime.config import Config


def add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    parser.add_argument("file", metavar="SESSION.mcap",
                        help="a finished recording (radrv record, up --record, demo)")
    parser.add_argument("-o", "--output", metavar="REPORT.html",
                        help="where to write the page (default: beside the recording, .html)")
    parser.add_argument("--json", action="store_true", help="also print the summary as one JSON object")
    parser.add_argument("--config", metavar="FILE",
                        help="read the session with this configuration instead of the one it recorded")
    parser.add_argument("--scenario", metavar="NAME|FILE",
                        help="the simulated world's scenario, for its hidden truth (default: the one the "
                        "recording names, if any)")


def run(args: argparse.Namespace) -> int:
    import json

    out = Path(args.output) if args.output else Path(args.file).with_suffix(".html")
    started = time.monotonic()
    page, summary = make_report(args.file, out, config=args.config, scenario=args.scenario,
                                progress=_progress())
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        robots = ", ".join(f"{r['robot']}: {r['attempts']} attempts, {r['completions']} completed, "
                           f"{r['aborts']} aborted, {r['commands']} commands" for r in summary["robots"])
        print(f"radrv report: {page} ({robots or 'no robots'}; {time.monotonic() - started:.1f} s)")
    return 0


def make_report(recording: str | Path, output: str | Path, *, config: str | None = None,
                scenario: str | None = None, progress: Progress | None = None) -> tuple[Path, dict[str, Any]]:
    """Read, summarise and draw one recording; (the page's path, the summary). Also what
    ``radrv demo`` calls on its own recording."""
    from radrv.record.metadata import override_file, recorded_config
    from radrv.record.report import write_report
    from radrv.record.session import read_session
    from radrv.record.summary import session_summary
    from radrv.runtime.instance import instance_of

    session = read_session(recording, progress)
    cfg = recorded_config(session.metadata, str(recording))
    if config:
        cfg = override_file(cfg, config)
    instance = instance_of(cfg)
    truth = _truth(scenario or session.metadata.get("simulation", {}).get("scenario"), cfg)
    summary = session_summary(session, instance, truth)
    return write_report(session, summary, instance, output, truth), summary


def _truth(scenario: str | None, cfg: Config) -> TruthAt | None:
    """The scenario's hidden truth per episode, at nominal and at the adapter's compliant speed."""
    if not scenario:
        return None
    from radrv.services.controller.scenario import load_scenario, model_params

    world = load_scenario(scenario)
    compliant = cfg.adapter.compliant_speed

    def truth_at(episode: int) -> tuple[dict[str, float], dict[str, float]]:
        t = world.truth_at(episode)
        return (model_params(t, 1.0, world.speed_exponent), model_params(t, compliant, world.speed_exponent))

    return truth_at


def _progress() -> Progress:
    """Progress on stderr for long files, one line rewritten in place on a terminal."""
    tty = sys.stderr.isatty()

    def show(read: int, total: int) -> None:
        share = f" ({read / total:.0%})" if total else ""
        sys.stderr.write(f"\rradrv report: {read} of {total} messages read{share}" + ("" if tty else "\n"))
        if tty and read >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show
