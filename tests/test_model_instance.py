"""One model instance for the whole loop: world, observer and verifier follow [model], and nothing
else may give the structure another value (issue: verdicts about the system being watched)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime.config import ModelSection, load_config
from radrv.runtime.conformance import ConformanceMonitor
from radrv.services.controller.scenario import load_scenario
from radrv.services.pipeline import Options, Pipeline


def built(tmp_path: Path, steps: int, retries: int) -> tuple[int, int, dict[str, int], int, int]:
    """(world's segments, controller's retry budget, verifier's compiled constants, segments and
    failed attempts the observer's conformance monitor allows), all from one configuration."""
    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, model=ModelSection(trajectory_steps=steps, retry_budget=retries),
                                  verifier=msgspec.structs.replace(cfg.verifier, cache_dir=str(tmp_path)))
    pipeline = Pipeline(cfg, Options(rate_hz=50.0))
    world, observer, verifier = pipeline.controller("r1"), pipeline.observer("r1"), pipeline.verifier("r1")
    constants = {k: int(v) for k, v in verifier.evaluator.artifact.data.constants.items()
                 if k in ("MAX_TIME_TRAJECTORY", "MAX_TIME")}
    assert observer.monitor is not None
    monitor = ConformanceMonitor(observer.monitor.shape)
    segments = 0
    while monitor.step(0) is None:  # segments done without a snag, until the model has none left
        segments += 1
    monitor = ConformanceMonitor(observer.monitor.shape)
    assert [monitor.step(dst) for dst in (1, 4, 6)] == [None] * 3  # a snag, confirmed, recovery tried
    failures = 0
    while monitor.step(6) is None:  # failed attempts, until the budget is spent
        failures += 1
    return world.segments, world.retry_budget, constants, segments, failures


@pytest.mark.parametrize(("steps", "retries"), [(4, 3), (2, 1), (6, 5)])
def test_world_observer_and_verifier_use_the_configured_instance(tmp_path: Path, steps: int,
                                                                 retries: int) -> None:
    segments, budget, constants, observed_segments, observed_failures = built(tmp_path, steps, retries)
    assert segments == observed_segments == constants["MAX_TIME_TRAJECTORY"] == steps
    assert budget == observed_failures == constants["MAX_TIME"] == retries


def test_the_shipped_defaults_agree() -> None:
    cfg = load_config()
    assert cfg.compile_constants()["MAX_TIME_TRAJECTORY"] == cfg.model.trajectory_steps
    assert cfg.compile_constants()["MAX_TIME"] == cfg.model.retry_budget
    assert all(load_scenario(name).segments is None for name in ("nominal", "snag_prone", "drifting",
                                                                 "unhelpful_user"))


def test_verifier_constants_that_disagree_are_refused_naming_both_values(tmp_path: Path) -> None:
    path = tmp_path / "radrv.toml"
    path.write_text("[model]\ntrajectory_steps = 4\n\n[verifier]\nconstants = { MAX_TIME_TRAJECTORY = 2 }\n")
    with pytest.raises(RadrvError, match=r"verifier.constants.MAX_TIME_TRAJECTORY = 2 disagrees with "
                                         r"model.trajectory_steps = 4"):
        load_config(path)
    path.write_text("[verifier]\nconstants = { MAX_TIME = 3, C_S2 = 10 }\n")  # the same value is fine
    assert load_config(path).compile_constants()["MAX_TIME"] == 3


def test_a_scenario_for_another_trajectory_length_is_refused_naming_both_values(tmp_path: Path) -> None:
    text = resources.files("radrv").joinpath("data/scenarios/nominal.toml").read_text()
    scenario = tmp_path / "eight.toml"
    scenario.write_text(text.replace("segment_s", "segments = 8\nsegment_s", 1))
    pipeline = Pipeline(load_config(), Options(scenario=str(scenario)))
    with pytest.raises(RadrvError, match=r"segments = 8 disagrees with model.trajectory_steps = 4"):
        pipeline.controller("r1")


def test_the_old_key_for_the_retry_budget_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "radrv.toml"
    path.write_text("[simulation]\nmax_attempts = 5\n")
    with pytest.raises(RadrvError, match=r"simulation.max_attempts is now model.retry_budget"):
        load_config(path)
