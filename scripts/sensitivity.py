"""The c0 x alpha sensitivity of the adaptive policy, as the table in docs/runtime.md ("Ageing").

For each prior weight of the dressing state s0 (``[estimator] state_c0.s0``) and ageing factor
(``[estimator] alpha``) it runs ``radrv evaluate --policy adaptive --json`` on the drifting scenario
and on a stationary one, on top of the shipped configuration (or ``--config``), and prints one
Markdown row each: mode agreement with the oracle, compliant fraction, and on drifting the lag from
the drift to the first dressing at the oracle's new mode.

    python scripts/sensitivity.py [--sessions 40] [--seed 5000] [--c0 3,10] [--alpha 1.0,1.02,1.2,1.4,1.7]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from radrv.runtime.config import load_config


def run(scenario: str, config: Path, sessions: int, seed: int) -> dict[str, float]:
    cmd = [sys.executable, "-m", "radrv.cli", "evaluate", "--scenario", scenario, "--policy", "adaptive",
           "--sessions", str(sessions), "--seed", str(seed), "--config", str(config), "--json"]
    out: dict[str, float] = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sessions", type=int, default=40)
    parser.add_argument("--seed", type=int, default=5000)
    parser.add_argument("--c0", default="3,10", help="values of state_c0.s0 (comma-separated)")
    parser.add_argument("--alpha", default="1.0,1.02,1.2,1.4,1.7", help="ageing factors (comma-separated)")
    parser.add_argument("--stationary", default="nominal", help="the stationary scenario (default nominal)")
    parser.add_argument("--config", help="a configuration to vary (default: the shipped one)")
    args = parser.parse_args()
    base = tomllib.loads(Path(args.config).read_text()) if args.config else {}
    shipped_c0 = dict(load_config(args.config).estimator.state_c0)
    print(f"| s0 c0 | alpha | drifting: agreement | compliant | drift lag (s) | {args.stationary}: agreement "
          "| compliant |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for c0 in (float(x) for x in args.c0.split(",")):
            for alpha in (float(x) for x in args.alpha.split(",")):
                estimator = {**base.get("estimator", {}), "alpha": alpha}
                # the table replaces the configured one whole: the other states keep their weights
                estimator["state_c0"] = {**shipped_c0, **estimator.get("state_c0", {}), "s0": c0}
                config = Path(tmp) / "c.toml"
                config.write_text(_toml({**base, "estimator": estimator}))
                d = run("drifting", config, args.sessions, args.seed)
                s = run(args.stationary, config, args.sessions, args.seed)
                print(f"| {c0:g} | {alpha:g} | {d['mode_agreement']:.2f} | {d['compliant_fraction']:.2f} | "
                      f"{d['drift_lag_s']:.1f} | {s['mode_agreement']:.2f} | {s['compliant_fraction']:.2f} |",
                      flush=True)


def _toml(data: dict[str, object]) -> str:
    """Tables of scalars and inline tables of scalars, as the configuration needs."""
    lines = []
    for section, table in data.items():
        assert isinstance(table, dict)
        lines.append(f"[{section}]")
        lines += [f"{key} = {_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


def _value(value: object) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return json.dumps(value)


if __name__ == "__main__":
    main()
