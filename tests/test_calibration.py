"""``radrv evaluate --calibration``: the world's per-attempt frequencies against the model's
predictions, on hand-computed cases and a short run; the full 2,000-attempt calibration is slow."""

from __future__ import annotations

import json

import pytest
from radrv.cli import main
from radrv.errors import RadrvError
from radrv.runtime.config import load_config
from radrv.services.calibration import QUANTITIES, calibrate, predictions, wilson
from radrv.services.controller.scenario import SHIPPED, load_scenario
from radrv.services.pipeline import Options, Pipeline


def test_wilson_interval_against_published_values() -> None:
    # the rule of three's better cousin: 0 of 10 at 95% reaches 0.2775 (z^2 / (n + z^2))
    assert wilson(0, 10, z=1.959964) == pytest.approx([0.0, 0.27753], abs=1e-5)
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(1 - hi) and lo < 0.5 < hi  # symmetric around one half
    assert wilson(0, 0) == [0.0, 1.0]


def point(**over: float) -> dict[str, float]:
    base = {"P2": 0.05, "P3": 0.3, "P4": 0.6, "P5": 0.0, "P6": 1.0, "P7": 0.5, "P8": 0.2, "P9": 0.9,
            "p10": 0.3}
    return {**base, **over}


def test_predictions_on_hand_computed_cases() -> None:
    cfg = load_config()
    pipeline = Pipeline(cfg, Options(scenario="nominal"))  # [model]: 4 segments, 3 autonomous attempts
    calm = predictions(pipeline, point(P2=0.0, P9=1.0))
    assert calm["abort"] == 0 and calm["escalation"] == 0 and calm["completion"] == pytest.approx(1)
    doomed = predictions(pipeline, point(P2=0.0, P9=0.0))  # the first segment escalates, unseen
    assert doomed["escalation"] == pytest.approx(1) and doomed["abort"] == pytest.approx(1)
    # no snag is ever seen: each of the trajectory's segments escalates with 1 - P9
    unseen = predictions(pipeline, point(P2=0.0, P9=0.9))
    assert unseen["escalation"] == pytest.approx(1 - 0.9**cfg.model.trajectory_steps)
    # a snag freed only autonomously, each attempt succeeding with 1/2, three attempts
    assert predictions(pipeline, point())["mitigation_success"] == pytest.approx(1 - 0.5**3)


def test_a_short_calibration_has_the_issues_shape_and_consistent_counts() -> None:
    pipeline = Pipeline(load_config(), Options(policy="fixed", scenario="snag_prone", confidences=False,
                                               rate_hz=50.0))
    out = calibrate(pipeline, attempts=30, seed=11)
    assert out["scenario"] == "snag_prone" and out["policy"] == "fixed" and out["attempts"] >= 30
    rows = {r["quantity"]: r for r in out["calibration"]}
    assert list(rows) == list(QUANTITIES) and {r["mode"] for r in rows.values()} == {"nominal"}
    assert rows["abort"]["observed"] + rows["completion"]["observed"] == pytest.approx(1)
    assert rows["escalation"]["observed"] <= rows["abort"]["observed"]  # every escalation aborts
    for r in rows.values():
        lo, hi = r["ci99"]
        assert lo <= r["observed"] <= hi
        assert 0 <= r["predicted_truth"] <= 1 and 0 <= r["predicted_estimate"] <= 1
    assert rows["abort"]["n"] == out["attempts"] and rows["mitigation_success"]["n"] > 0
    assert calibrate(pipeline, attempts=30, seed=11, workers=2) == out  # rounds on two workers: the same


def test_calibration_refuses_what_has_no_single_truth(capsys) -> None:
    with pytest.raises(RadrvError, match="one speed"):
        calibrate(Pipeline(load_config(), Options(policy="adaptive", scenario="nominal")), 10, 0)
    with pytest.raises(RadrvError, match="drifts"):
        calibrate(Pipeline(load_config(), Options(policy="fixed", scenario="drifting")), 10, 0)
    assert main(["evaluate", "--calibration", "--policy", "none", "--scenario", "nominal", "--attempts",
                 "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {r["mode"] for r in out["calibration"]} == {"compliant"}


STEADY = [s for s in SHIPPED if not load_scenario(s).drift]  # a single truth to predict at


@pytest.mark.slow
@pytest.mark.parametrize("scenario", STEADY)
@pytest.mark.parametrize("policy", ["fixed", "none"])
def test_the_model_at_the_hidden_truth_predicts_what_the_world_does(scenario: str, policy: str) -> None:
    """Over 2,000 attempts the prediction at the truth lies in the observed interval. These are 32
    checks (8 runs, 4 quantities): at 99% each, one in four runs of the whole set would fail by
    chance alone, so each check is held at the family's 99% (Bonferroni, 1 - 0.01/32 each); the
    report (``radrv evaluate --calibration``) shows the plain 99% intervals."""
    from statistics import NormalDist

    checks = len(STEADY) * 2 * 4
    z = NormalDist().inv_cdf(1 - 0.01 / checks / 2)
    pipeline = Pipeline(load_config(), Options(policy=policy, scenario=scenario, confidences=False,
                                               rate_hz=50.0))
    for row in calibrate(pipeline, attempts=2000, seed=0)["calibration"]:
        lo, hi = wilson(round(row["observed"] * row["n"]), row["n"], z)
        assert lo <= row["predicted_truth"] <= hi, row
