"""One model instance for the whole loop: world, observer and verifier follow [model], and nothing
else may give the structure another value (issue: verdicts about the system being watched)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.artifact_source import shipped
from radrv.runtime.config import Config, ModelSection, load_config
from radrv.runtime.conformance import ConformanceMonitor
from radrv.runtime.messages import SPEED_MODES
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


# The appendix's branch table, by hand from models/rad_snag.pm (Appendix A): state -> (target,
# parameter) in command order, "" for the complement.
APPENDIX_BRANCHES = {
    0: ((0, "P9"), (1, "P2"), (2, "")), 1: ((1, "P3"), (4, "P4"), (2, "")),
    4: ((5, "P5"), (6, "P6"), (8, "")), 5: ((4, "P8"), (7, "")), 6: ((7, "P7"), (6, "")),
    9: ((9, "p10"), (0, "")),
}


def variant(model: str, steps: int, retries: int, **verifier: str) -> Config:
    """The defaults with another model, trajectory length and retry budget: configuration only."""
    cfg = load_config()
    return msgspec.structs.replace(cfg, model=ModelSection(trajectory_steps=steps, retry_budget=retries),
                                   verifier=msgspec.structs.replace(cfg.verifier, model=str(shipped(model)),
                                                                    **verifier))


def test_the_branch_table_is_read_off_the_chain() -> None:
    from radrv.runtime.instance import instance_of

    for model in ("rad_snag_runtime.pm", "rad_snag.pm"):
        inst = instance_of(variant(model, 3, 3))
        assert {s: tuple(tuple(b) for b in bs) for s, bs in inst.branches.items()} == APPENDIX_BRANCHES
        assert inst.params == ("P9", "P2", "P3", "P4", "P5", "P6", "P8", "P7", "p10")
        assert inst.decision == ("P5", "P6") and inst.initial == 0 and inst.dressing == {0, 1}
        assert inst.names[4] == "mitigationStrategy" and inst.branch_index(6, 6) == 1
    # a parameter fixed by a constant is no branch to learn: s9 is deterministic without p10
    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, verifier=msgspec.structs.replace(
        cfg.verifier, constants={**cfg.verifier.constants, "p10": 0.25}))
    assert 9 not in instance_of(cfg).branches and "p10" not in instance_of(cfg).params


def test_a_variant_runs_with_configuration_changes_only(tmp_path: Path) -> None:
    """Another trajectory length and retry budget, and the appendix's model: the whole closed loop
    runs, every observed step conforms but the ones the model lacks, and the estimator learns."""
    for model, steps, retries in (("rad_snag_runtime.pm", 6, 2), ("rad_snag.pm", 3, 3)):
        cfg = variant(model, steps, retries, cache_dir=str(tmp_path))
        loop = Pipeline(cfg, Options(scenario="nominal", seed=1, rate_hz=50.0)).closed_loop("r1", record=True)
        records = loop.run(3)
        assert len(records) == 3
        steps_seen = [m for t, m in loop.bus.log if t == keys.TRANSITION]
        segments = [m for m in steps_seen if m.src == 0 and m.dst == 0]
        assert len(segments) >= 3 * (steps - 2)
        # each segment's evidence is credited to the speed mode it began in
        assert loop.estimator.instance.params and sum(loop.estimator.beliefs[mode][0].count
                                                      for mode in SPEED_MODES) == len(
            [m for m in steps_seen if m.src == 0 and m.dst in (0, 1, 2)])
        for mode in SPEED_MODES:
            assert loop.estimator.beliefs[mode][0].count == len(
                [m for m in steps_seen if m.src == 0 and m.dst in (0, 1, 2) and m.mode == mode])
        verdicts = [m for t, m in loop.bus.log if t == keys.VERDICT]
        assert verdicts and all(verdicts[-1].at(mode)["H1"].value is not None for mode in SPEED_MODES)


@pytest.mark.parametrize(("edit", "message"), [
    (('to = ["snagMitigated"]', 'to = ["snagFreed"]'), r"rule\[\d+\]\.to: 'snagFreed' is not a state"),
    (('on = "cannot_help"', 'on = "help_given"'),
     r"rule\[\d+\]: a second rule for 'help_given' in requestHRI"),
    (("moveHome = 9\n", "moveHome = 19\n"), r"states: no name for s = 9"),
    (('variable = "s"', 'variable = "stage"'), r"variable: the model .* has no variable 'stage'"),
])
def test_a_broken_observation_file_is_refused_naming_the_place(tmp_path: Path, edit: tuple[str, str],
                                                              message: str) -> None:
    from radrv.runtime.instance import OBSERVATION, instance_of

    path = tmp_path / "broken.observe.toml"
    path.write_text(shipped(OBSERVATION).read_text().replace(*edit, 1))
    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, model=msgspec.structs.replace(cfg.model, observation=str(path)))
    with pytest.raises(RadrvError, match=f"{path}: {message}"):
        instance_of(cfg)


def test_an_event_the_observer_does_not_recognise_is_refused(tmp_path: Path) -> None:
    from radrv.runtime.instance import OBSERVATION

    path = tmp_path / "typo.observe.toml"
    path.write_text(shipped(OBSERVATION).read_text().replace('on = "snag_detected"', 'on = "snag_detectd"'))
    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, model=msgspec.structs.replace(cfg.model, observation=str(path)))
    with pytest.raises(RadrvError, match="recognises no event 'snag_detectd'"):
        Pipeline(cfg).observer("r1")


def test_no_abstract_state_is_a_dead_end_for_the_observer() -> None:
    """From every state some event leads back to dressing, so the observer follows the world
    whatever it does (and reports what the model cannot explain), never stuck while it goes on."""
    from radrv.runtime.instance import instance_of

    inst = instance_of(load_config())
    step: dict[int, set[int]] = {}
    for (_event, src), rule in inst.rules.items():
        step.setdefault(src, set()).add(rule.path[-1])
    for state in inst.names:
        seen, todo = {state}, [state]
        while todo:
            for nxt in step.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        assert inst.initial in seen, inst.names[state]


def test_an_escalation_the_controller_does_not_abort_does_not_stick_the_observer() -> None:
    """A hard force peak with no abort after it (a robot whose limits are elsewhere): the model says
    an escalation ends in an abort, so what follows is reported as non-conforming, and tracked."""
    from radrv.runtime.conformance import ConformanceMonitor
    from radrv.runtime.instance import instance_of
    from test_observer_tracker import Script

    inst = instance_of(load_config())
    s = Script(ConformanceMonitor(inst.shape)).mode("nominal").force(40, 0.2).force(0, 1)
    s.segment_done().segment_done().segment_done().segment_done(complete=True)
    s.mode("home").mode("nominal", episode=1).force(0, 1).segment_done()
    assert s.transitions == [(0, 2), (2, 3), (3, 9), (9, 0), (0, 0)]
    violations = [(m.src, m.dst) for t, m in s.outputs if t == keys.CONFORMANCE]
    assert violations == [(2, 3)]
