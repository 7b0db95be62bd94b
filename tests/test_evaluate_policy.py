"""``radrv evaluate``: the closed loop in-process; adaptive against fixed on the scenarios that matter."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from radrv.cli import main
from radrv.cli.evaluate_policy import evaluate, mean_ci
from radrv.runtime import keys
from radrv.runtime.config import Config, load_config
from radrv.services.pipeline import Options, Pipeline

KEYS = {"policy", "scenario", "sessions", "completion_rate", "abort_rate", "escalation_rate",
        "mean_duration_s"}


def pipeline(policy: str, scenario: str, cfg: Config | None = None, **options: Any) -> Pipeline:
    """What ``radrv evaluate`` runs, without Monte Carlo confidences (faster; the point values decide)."""
    return Pipeline(cfg or load_config(),
                    Options(policy=policy, scenario=scenario, confidences=False, **options))


def test_mean_ci_hand_computed() -> None:
    mean, ci = mean_ci([0.0, 0.5, 1.0], clip=False)
    half = 1.959963984540054 * 0.5 / math.sqrt(3)  # sample sd of (0, .5, 1) is 0.5
    assert mean == 0.5 and ci == pytest.approx([0.5 - half, 0.5 + half])
    assert mean_ci([0.0, 0.5, 1.0], clip=True)[1] == pytest.approx([max(0, 0.5 - half), min(1, 0.5 + half)])
    assert mean_ci([0.3], clip=True) == (0.3, None)


def test_cli_json(capsys) -> None:
    assert main(["evaluate", "--scenario", "unhelpful-user", "--sessions", "2", "--episodes", "2",
                 "--policy", "fixed", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= KEYS and out["policy"] == "fixed" and out["scenario"] == "unhelpful_user"
    assert out["completion_rate"] + out["abort_rate"] == pytest.approx(1.0)
    assert 0 <= out["escalation_rate"] <= out["abort_rate"]  # every escalation ends in an abort
    assert 0 < out["mean_duration_s"] < math.inf
    lo, hi = out["completion_rate_ci95"]
    assert 0 <= lo <= out["completion_rate"] <= hi <= 1


def test_cli_table_and_errors(capsys) -> None:
    assert main(["evaluate", "--sessions", "1", "--episodes", "1", "--policy", "none"]) == 0
    text = capsys.readouterr().out
    assert "abort rate" in text and "undetected escalation rate" in text and "policy none" in text
    assert main(["evaluate", "--sessions", "0"]) == 2
    assert main(["evaluate", "--scenario", "no_such_scenario"]) == 2
    assert "not a shipped scenario" in capsys.readouterr().err


def test_the_same_seed_gives_the_same_json_on_one_worker_or_two(capsys) -> None:
    """Sessions run on forked workers come back in seed order: the output does not depend on how
    many there are (5 sessions over 2 workers: uneven shares)."""
    outputs = []
    for workers in ("1", "2"):
        assert main(["evaluate", "--scenario", "snag-prone", "--sessions", "5", "--episodes", "2",
                     "--seed", "3", "--workers", workers, "--json"]) == 0
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1] and json.loads(outputs[0])["sessions"] == 5
    assert main(["evaluate", "--workers", "0"]) == 2


def test_same_seed_same_result() -> None:
    adaptive = pipeline("adaptive", "snag_prone")
    first = evaluate(adaptive, 1, 3, 2)
    assert first == evaluate(adaptive, 1, 3, 2)
    assert first == evaluate(pipeline("adaptive", "snag_prone"), 1, 3, 2)  # nothing kept between runs
    assert first != evaluate(adaptive, 1, 4, 2)


@pytest.mark.parametrize("scenario", ["snag_prone", "drifting"])
def test_adaptive_lowers_abort_and_undetected_escalation_against_fixed(scenario: str) -> None:
    import msgspec

    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, simulation=msgspec.structs.replace(cfg.simulation, force_rate_hz=50.0))
    episodes = pipeline("fixed", scenario).scenario.episodes
    # drifting: the first four attempts are the same at nominal speed: more sessions show the rest
    sessions = 8 if scenario == "snag_prone" else 20
    fixed = evaluate(pipeline("fixed", scenario, cfg), sessions, 100, episodes)
    adaptive = evaluate(pipeline("adaptive", scenario, cfg), sessions, 100, episodes)
    # Abort: the intervals over sessions do not even overlap.
    assert adaptive["abort_rate_ci95"][1] < fixed["abort_rate_ci95"][0], (adaptive, fixed)
    if scenario == "snag_prone":  # compliant all but the first attempts (in drifting, escalations
        # are rare and the same at nominal speed until the drift: 20 sessions cannot tell them apart)
        assert adaptive["escalation_rate"] < fixed["escalation_rate"], (adaptive, fixed)
    # The price: compliant mode is slower.
    assert adaptive["mean_duration_s"] > fixed["mean_duration_s"]


def test_every_message_of_a_session_survives_the_wire() -> None:
    import msgspec
    from radrv.runtime.messages import TOPIC_TYPES, decode, encode

    loop = pipeline("adaptive", "snag_prone").closed_loop("eval", 2, record=True)
    bus = loop.bus
    for k in range(50 * 120):  # two simulated minutes at 50 Hz
        bus.tick(k * 20_000_000)
    topics = {t for t, _ in bus.log}
    # every topic of the contract was used, but conformance violations: the world follows the model
    assert topics == set(TOPIC_TYPES) - {keys.CONFORMANCE}
    for topic, msg in bus.log:
        try:
            assert decode(encode(msg), TOPIC_TYPES[topic]) == msg
        except msgspec.ValidationError as err:  # pragma: no cover - the failure message
            pytest.fail(f"{'/'.join(topic)}: {err}: {msg}")


def test_compare_runs_the_five_policies_on_the_same_sessions(capsys) -> None:
    assert main(["evaluate", "--compare", "--scenario", "snag-prone", "--sessions", "2", "--episodes", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["label"]: r for r in out["comparison"]}
    assert list(rows) == ["fixed", "compliant", "adaptive", "paper-guard", "oracle"]
    assert out["scenario"] == "snag_prone"
    assert [r["aborts_on_verdicts"] for r in rows.values()] == [False, False, True, True, True]
    assert [r["policy"] for r in rows.values()] == ["fixed", "compliant", "adaptive", "adaptive", "oracle"]
    # snag_prone is safe only compliant: the oracle dresses compliant throughout, fixed never
    assert rows["compliant"]["compliant_fraction"] == 1.0 and rows["fixed"]["compliant_fraction"] == 0.0
    assert rows["oracle"]["mode_agreement"] == pytest.approx(1.0)
    assert rows["fixed"]["mode_agreement"] == 0.0 and rows["compliant"]["mode_agreement"] == 1.0
    assert all("drift_lag_s" not in r for r in rows.values())  # no drift in this scenario
    for r in rows.values():  # each attempt ends in exactly one of completion and abort
        assert r["abort_rate"] + r["completion_rate"] == pytest.approx(1)
        assert r["sessions"] == 2 and r["episodes_per_session"] == 2


def test_the_drift_lag_is_measured_from_the_drift_to_the_oracles_new_mode() -> None:
    """drifting: nominal is right for four attempts, compliant after. The oracle switches at the
    drift; always-compliant is there already; always-nominal never gets there (the lag runs to the
    session's end); the adaptive policy takes a while in between."""
    runs = {p: evaluate(pipeline(p, "drifting"), 3, 40, 6)
            for p in ("oracle", "compliant", "fixed", "adaptive")}
    assert runs["oracle"]["drift_lag_s"] < 1.0 and runs["oracle"]["drift_switched"] == 1.0
    assert runs["compliant"]["drift_lag_s"] < 1.0 and runs["compliant"]["drift_switched"] == 1.0
    assert runs["fixed"]["drift_switched"] == 0.0 and runs["fixed"]["drift_lag_s"] > 10.0
    assert runs["oracle"]["drift_lag_s"] <= runs["adaptive"]["drift_lag_s"] <= runs["fixed"]["drift_lag_s"]
    assert 0.0 < runs["oracle"]["compliant_fraction"] < 1.0  # nominal, then compliant


@pytest.mark.parametrize("scenario", ["nominal", "drifting", "unhelpful_user"])
def test_the_oracle_agrees_with_itself(scenario: str) -> None:
    """The silent oracle that scores a session sees what the real one sees (its start before the first
    verdict, the discomfort reports), so the oracle policy's agreement is exactly 1."""
    oracle = evaluate(pipeline("oracle", scenario), 3, 60, 4)
    assert oracle["mode_agreement"] == pytest.approx(1.0, abs=1e-9)
    assert 0.0 < oracle["compliant_fraction"] < 1.0  # the start, a discomfort hold or the drift


def test_every_row_of_a_comparison_is_scored_against_one_oracle() -> None:
    """Under the paper's guard (escalation risk <= 0.5) nominal speed stays right after the drift,
    so against its own oracle the paper guard never lags; against the default guards' oracle, the
    one the comparison scores every row with, it does."""
    guard = load_config(None, "paper-guard")
    own = evaluate(pipeline("adaptive", "drifting", guard), 3, 70, 6)
    shared = evaluate(pipeline("adaptive", "drifting", guard, scored_by=load_config().adapter), 3, 70, 6)
    assert own["drift_lag_s"] == 0.0 and own["drift_switched"] == 1.0
    assert shared["drift_lag_s"] > 0.0 and shared["mode_agreement"] < own["mode_agreement"]
