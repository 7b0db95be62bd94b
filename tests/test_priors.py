"""``radrv priors``: empirical-Bayes population priors from recorded sessions."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path

import pytest
from mcap_rewrite import rewrite
from radrv.errors import RadrvError
from radrv.record.priors import MAX_WEIGHT, _log_marginal, fit, learn, session_counts
from radrv.runtime.config import load_config
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import Transition

INSTANCE = instance_of(load_config())
SESSIONS = sorted((Path(__file__).parent / "data" / "sessions").glob("*.mcap"))


def step(src: int, dst: int, mode: str = "nominal") -> Transition:
    return Transition(robot="r1", stamp_ns=0, seq=0, src=src, dst=dst, src_name="", dst_name="", cause="",
                      mode=mode)  # type: ignore[arg-type]


def test_the_marginal_likelihood_by_hand() -> None:
    # Beta(1, 1) (weight 2, means 1/2): one success has probability 1/2, then a second one 2/3
    assert _log_marginal(2.0, (0.5, 0.5), [(1, 0)]) == pytest.approx(math.log(0.5))
    assert _log_marginal(2.0, (0.5, 0.5), [(2, 0)]) == pytest.approx(math.log(0.5 * 2 / 3))
    # two sessions are independent draws: their log-likelihoods add
    assert _log_marginal(2.0, (0.5, 0.5), [(1, 0), (0, 1)]) == pytest.approx(2 * math.log(0.5))


def test_steps_are_counted_per_mode_in_the_dressing_states_and_shared_elsewhere() -> None:
    counts = session_counts([step(0, 0), step(0, 1, "compliant"), step(0, 0, "compliant"), step(6, 7),
                             step(6, 6, "compliant"), step(3, 9)], INSTANCE)  # s3 -> s9: no evidence
    s0 = [b.dst for b in INSTANCE.branches[0]]
    assert counts[("nominal", 0)][s0.index(0)] == 1 and sum(counts[("nominal", 0)]) == 1
    assert sum(counts[("compliant", 0)]) == 2 and counts[("compliant", 0)][s0.index(1)] == 1
    assert sum(counts[("", 6)]) == 2 and ("nominal", 6) not in counts  # s6 is learnt at every speed alike
    assert all(state != 3 for _, state in counts)


def _sessions(rates: list[float], n: int, rng: random.Random) -> list[dict]:
    """Sessions of ``n`` steps out of s6 each, the autonomous attempt succeeding at each session's rate."""
    out = []
    for rate in rates:
        wins = sum(rng.random() < rate for _ in range(n))
        out.append(session_counts([step(6, 7)] * wins + [step(6, 6)] * (n - wins), INSTANCE))
    return out


def test_agreeing_sessions_make_a_heavy_prior_and_differing_ones_a_light_one() -> None:
    rng = random.Random(11)
    same = {p.state: p for p in fit(_sessions([0.6] * 40, 30, rng), INSTANCE)}[6]
    apart = {p.state: p for p in fit(_sessions([0.1, 0.9] * 20, 30, rng), INSTANCE)}[6]
    success = [b.dst for b in INSTANCE.branches[6]].index(7)
    assert same.means[""][success] == pytest.approx(0.6, abs=0.03)  # the pooled frequency
    assert apart.means[""][success] == pytest.approx(0.5, abs=0.03)
    assert same.weight > 100 and apart.weight < 5, (same.weight, apart.weight)
    assert same.weight <= MAX_WEIGHT and same.sessions == 40 and same.observations == 1200


def test_the_shipped_sessions_give_a_configuration_evaluate_runs(tmp_path: Path) -> None:
    out = tmp_path / "priors.toml"
    run = subprocess.run([sys.executable, "-m", "radrv.cli", "priors", *map(str, SESSIONS), "-o", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert f"{len(SESSIONS)} sessions" in run.stdout
    cfg = load_config(out)  # accepted as it is
    assert set(cfg.estimator.priors) == set(INSTANCE.params)
    assert set(cfg.estimator.mode_priors) == {"compliant"}
    assert {"s0", "s1"} <= set(cfg.estimator.state_c0)
    done = subprocess.run([sys.executable, "-m", "radrv.cli", "evaluate", "--config", str(out), "--scenario",
                           "nominal", "--sessions", "2", "--episodes", "2", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


def test_a_recording_without_transitions_is_one_line(tmp_path: Path) -> None:
    bare = tmp_path / "bare.mcap"
    rewrite(SESSIONS[0], bare, lambda records: [r for r in records if not r.topic.endswith("/transition")])
    with pytest.raises(RadrvError, match=r"bare\.mcap: no transitions"):
        learn([bare], INSTANCE)
    run = subprocess.run([sys.executable, "-m", "radrv.cli", "priors", str(bare), "-o",
                          str(tmp_path / "p.toml")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "no transitions" in run.stderr
    assert not (tmp_path / "p.toml").exists()
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    run = subprocess.run([sys.executable, "-m", "radrv.cli", "priors", str(text)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "not an MCAP recording" in run.stderr
