"""The simulated controller and world: determinism, sample timing, noise, reactive behaviours, commands."""

from __future__ import annotations

import itertools
import math
import random
import statistics
from collections import Counter

import msgspec
import pytest
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import ModelSection, SimulationSection
from radrv.runtime.messages import Command, ControllerState, Wrench, decode, encode
from radrv.services.controller.lowlevel import SimulatedController
from radrv.services.controller.scenario import SHIPPED, Scenario, Truth, load_scenario, model_params
from radrv.services.controller.world import DressingWorld
from radrv.services.observer.tagging import classify

SIM = SimulationSection(force_rate_hz=50.0)
MODEL = ModelSection()


def controller(scn: Scenario, seed: int, cfg: SimulationSection = SIM) -> SimulatedController:
    return SimulatedController("r1", cfg, MODEL, scn, seed=seed)


def scenario(**truth: float):
    base = load_scenario("nominal")
    return msgspec.structs.replace(base, truth=msgspec.structs.replace(base.truth, **truth))


def run(ctl: SimulatedController, seconds: float, every_s: float | None = None, commands=None) -> list:
    """Tick ``ctl`` for ``seconds`` (every sample, or every ``every_s``); returns all its outputs."""
    period = every_s or 1 / ctl.cfg.force_rate_hz
    out = []
    for k in range(round(seconds / period) + 1):
        now = round(k * period * 1e9)
        if commands is not None:
            for cmd in commands(now):
                out.extend(ctl.handle(keys.COMMAND, cmd))
        out.extend(ctl.tick(now))
    return out


def continue_every(period_s: float, valid_for_s: float = 1.0):
    state = {"next": 0, "seq": 0}

    def commands(now: int) -> list[Command]:
        if now < state["next"]:
            return []
        state["next"] = now + round(period_s * 1e9)
        state["seq"] += 1
        return [Command(robot="r1", stamp_ns=now, seq=state["seq"], action="continue", speed_scale=1.0,
                        force_limit_n=30.0, valid_for_s=valid_for_s, reason="test")]
    return commands


def test_same_seed_same_session_bit_for_bit() -> None:
    a = run(controller(load_scenario("snag_prone"), seed=5), 120.0)
    b = run(controller(load_scenario("snag_prone"), seed=5), 120.0)
    c = run(controller(load_scenario("snag_prone"), seed=6), 120.0)
    assert [(t, encode(m)) for t, m in a] == [(t, encode(m)) for t, m in b]
    assert [encode(m) for _, m in a] != [encode(m) for _, m in c]


def test_coarse_ticks_give_the_same_samples() -> None:
    fine = run(controller(load_scenario("snag_prone"), seed=2), 60.0)
    coarse = run(controller(load_scenario("snag_prone"), seed=2), 60.0, every_s=0.1)
    assert [encode(m) for _, m in fine] == [encode(m) for _, m in coarse]


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_sample_rate_and_noise_level(rate_hz: float) -> None:
    cfg = SimulationSection(force_rate_hz=rate_hz)
    out = run(controller(scenario(snag=0.0), seed=1, cfg=cfg), 10.0)
    stamps = [m.stamp_ns for t, m in out if t == keys.WRENCH]
    assert len(stamps) == round(10 * rate_hz) + 1
    period = round(1e9 / rate_hz)
    assert {b - a for a, b in itertools.pairwise(stamps)} <= {period, period + 1}
    mags = [math.dist((0, 0, 0), (m.force.x, m.force.y, m.force.z)) for t, m in out if t == keys.WRENCH]
    # Filtered Gaussian noise: the same spread at every rate (10 s holds ~300 correlation times).
    assert statistics.fmean(mags) == pytest.approx(cfg.baseline_n, abs=0.1)
    assert statistics.stdev(mags) == pytest.approx(cfg.noise_n, rel=0.2)


def modes(out: list) -> list[str]:
    return [m.mode for t, m in out if t == keys.CONTROLLER_STATE]


def test_no_command_stream_means_compliant_and_a_lapsed_one_too() -> None:
    ctl = controller(scenario(snag=0.0), seed=1)
    first = run(ctl, 0.0)
    state = next(m for t, m in first if t == keys.CONTROLLER_STATE)
    assert (state.mode, state.speed_scale, state.command_seq) == ("compliant", SIM.compliant_speed, -1)
    cmd = Command(robot="r1", stamp_ns=ctl.now_ns, seq=7, action="continue", speed_scale=1.0,
                  force_limit_n=30.0, valid_for_s=1.0, reason="test")
    nominal = [m for t, m in ctl.handle(keys.COMMAND, cmd) if t == keys.CONTROLLER_STATE]
    assert nominal[-1].mode == "nominal" and nominal[-1].command_seq == 7
    later = []
    for k in range(1, 100):
        later.extend(ctl.tick(round(k * 0.02e9)))
    lapsed = [m for t, m in later if isinstance(m, ControllerState)]
    assert lapsed[-1].mode == "compliant" and lapsed[-1].command_seq == -1
    assert lapsed[-1].stamp_ns - cmd.stamp_ns == pytest.approx(1.0e9, abs=0.021e9)


def test_force_limit_stops_and_aborts_without_any_high_level() -> None:
    ctl = controller(scenario(snag=1.0, detectable=0.0, pain_escalation=0.0), seed=3)
    out = run(ctl, 8.0)
    assert ctl.records[0].outcome == "abort" and ctl.records[0].escalated
    assert ctl.records[0].reactions == ["force_limit"]
    assert modes(out)[:3] == ["compliant", "abort", "home"]
    peak = max(m.force.z for t, m in out if isinstance(m, Wrench))
    assert peak < SIM.baseline_n + SIM.escalation_n  # stopped on the way up


def test_pain_slows_down_then_stop_aborts() -> None:
    ctl = controller(scenario(snag=1.0, detectable=0.0, pain_escalation=1.0), seed=3)
    out = run(ctl, 8.0)
    said = [m for t, m in out if t == keys.UTTERANCE]
    assert (said[1].stamp_ns - said[0].stamp_ns) / 1e9 == pytest.approx(SIM.pain_repeat_s, abs=0.021)
    speeds = [m.speed_scale for t, m in out if isinstance(m, ControllerState)]
    assert speeds[:2] == [SIM.compliant_speed, pytest.approx(SIM.compliant_speed * SIM.pain_slowdown)]
    assert ctl.records[0].reactions == ["pain_slowdown", "pain_abort"]


def test_repeated_discomfort_aborts_the_attempt() -> None:
    ctl = controller(scenario(snag=0.0, discomfort=1.0), seed=3)
    run(ctl, 30.0)
    assert ctl.records[0].reactions == ["pain_slowdown"] * 3 + ["discomfort_abort"]


def test_stopped_at_a_snag_the_controller_uses_its_default_after_the_timeout() -> None:
    ctl = controller(scenario(snag=1.0, detectable=1.0, monitor_stay=0.0, confirm=1.0,
                                                  autonomous_success=1.0), seed=4)
    out = run(ctl, 12.0)
    states = [m for t, m in out if isinstance(m, ControllerState)]
    stop = next(m for m in states if m.mode == "mitigation")
    start = next(m for m in states if m.mode == "autonomous")
    assert (start.stamp_ns - stop.stamp_ns) / 1e9 == pytest.approx(SIM.decision_timeout_s, abs=0.021)
    assert ctl.records[0].snags >= 1 and ctl.records[0].autonomous_attempts >= 1


def test_mitigation_command_is_executed_and_hri_answers_come_from_the_user() -> None:
    ctl = controller(scenario(snag=1.0, detectable=1.0, monitor_stay=0.0, confirm=1.0,
                                                  hri_success=1.0), seed=4)
    out = []
    for k in range(1000):
        now = round(k * 0.02e9)
        out.extend(ctl.tick(now))
        if ctl.phase == "mitigation":
            out.extend(ctl.handle(keys.COMMAND, Command(
                robot="r1", stamp_ns=now, seq=k, action="hri", speed_scale=0.5, force_limit_n=20.0,
                valid_for_s=1.0, reason="test")))
    assert "hri" in modes(out) and "autonomous" not in modes(out)
    said = [classify(m, 0.6).name for t, m in out if t == keys.UTTERANCE]
    assert said[0] == "help_given" and ctl.records[0].hri_requests >= 1


def test_a_command_that_stops_the_robot_where_it_stands_is_refused_on_the_wire() -> None:
    """Speed or force limit 0 would freeze the robot mid-motion (abort is the way to stop): the
    schema refuses them, naming the field."""
    for field in ("speed_scale", "force_limit_n", "valid_for_s"):
        bad = Command(robot="r1", stamp_ns=0, seq=1, action="continue", speed_scale=1.0, force_limit_n=30.0,
                      valid_for_s=1.0, reason="")
        with pytest.raises(msgspec.ValidationError, match=rf"\$\.{field}"):
            decode(encode(msgspec.structs.replace(bad, **{field: 0.0})), Command)


def test_a_rogue_command_never_takes_the_controller_outside_its_envelope() -> None:
    """Speed scale 1.5, force limit 10^6, validity 10^290: clamped to the controller's own limits
    (speed 1, force 30 N, 3 s), said in its state; and compliant once the 3 s are over."""
    ctl = controller(scenario(snag=0.0), seed=1)
    ctl.tick(0)
    rogue = Command(robot="r1", stamp_ns=0, seq=7, action="continue", speed_scale=1.5, force_limit_n=1e6,
                    valid_for_s=1e290, reason="rogue")
    out = ctl.handle(keys.COMMAND, rogue)
    [state] = [m for t, m in out if t == keys.CONTROLLER_STATE]
    assert (state.mode, state.speed_scale, state.force_limit_n) == ("nominal", SIM.max_speed_scale,
                                                                    SIM.nominal_force_limit_n)
    assert state.envelope == ("clamped: speed_scale 1.5 > 1, force_limit_n 1e+06 > 30, "
                              "valid_for_s 1e+290 > 3")
    states = [m for t, m in run(ctl, 4.0) if t == keys.CONTROLLER_STATE]
    assert all(m.speed_scale <= SIM.max_speed_scale and m.force_limit_n <= SIM.nominal_force_limit_n
               for m in states)
    late = [m for m in states if m.stamp_ns > 3e9]  # the clamped validity is over
    assert late and all(m.mode == "compliant" and m.envelope == "" for m in late)
    assert all(m.mode == "nominal" for m in states if m.stamp_ns <= 3e9)
    within = Command(robot="r1", stamp_ns=0, seq=8, action="continue", speed_scale=1.0, force_limit_n=30.0,
                     valid_for_s=1.0, reason="adapter")
    assert ctl.handle(keys.COMMAND, within) and ctl.envelope == ""


def test_hidden_truth_maps_onto_the_model_and_speed_lowers_the_snag_rate() -> None:
    sc = load_scenario("snag_prone")
    cfg = SimulationSection()
    for speed in (1.0, 0.5):
        world = DressingWorld(sc, cfg, random.Random(11))
        n = 40_000
        kinds = Counter(world.plan_segment(caught=False, speed=speed).kind for _ in range(n))
        truth = model_params(sc.truth, speed, sc.speed_exponent)
        se = 4 * math.sqrt(0.25 / n)
        assert kinds["clear"] / n == pytest.approx(truth["P9"], abs=se)
        assert kinds["catch"] / n == pytest.approx(truth["P2"], abs=se)
    slow = model_params(sc.truth, 0.5, sc.speed_exponent)
    assert 1 - slow["P9"] == pytest.approx((1 - model_params(sc.truth)["P9"]) * 0.25)


def test_shipped_scenarios_load_and_drift() -> None:
    for name in SHIPPED:
        assert load_scenario(name).name == name
        assert load_scenario(name.replace("_", "-")).name == name  # as a CLI user types it
    drifting = load_scenario("drifting")
    at = drifting.drift[0].at_episode
    assert drifting.truth_at(at - 1).snag < drifting.truth_at(at).snag
    assert drifting.truth_at(at).autonomous_success < drifting.truth_at(0).autonomous_success


def test_bad_scenarios_are_reported_with_their_place(tmp_path) -> None:
    with pytest.raises(RadrvError, match="not a shipped scenario"):
        load_scenario("no_such")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndescription = ""\n[truth]\nsnag = 1.5\n')
    with pytest.raises(RadrvError, match=r"bad\.toml"):
        load_scenario(str(bad))
    with pytest.raises(msgspec.ValidationError, match="snag"):
        msgspec.convert({**msgspec.structs.asdict(load_scenario("nominal").truth), "snag": 2.0}, Truth)


def test_a_lost_adapter_is_a_silent_one_and_an_abort_in_force_holds_the_robot_home() -> None:
    ctl = controller(scenario(snag=0.0), seed=1)
    run(ctl, 1.0)
    go = Command(robot="r1", stamp_ns=ctl.now_ns, seq=1, action="continue", reason="test", speed_scale=1.0,
                 force_limit_n=30.0, valid_for_s=1.0)
    ctl.handle(keys.COMMAND, go)
    assert ctl._set_point()[0] == "nominal"
    out = ctl.dependency("adapter", False, ctl.now_ns)
    states = [m for t, m in out if t == keys.CONTROLLER_STATE]
    assert ctl._set_point()[0] == "compliant" and states and states[-1].speed_scale == SIM.compliant_speed
    # the validity runs on the controller's own clock: a command stamped long ago is valid on arrival
    late = msgspec.structs.replace(go, seq=2, stamp_ns=0)
    ctl.handle(keys.COMMAND, late)
    assert ctl._set_point()[0] == "nominal"


def test_an_abort_in_force_holds_the_robot_at_home_until_it_is_lifted() -> None:
    ctl = controller(scenario(snag=0.0, stay_home=0.0), seed=2)
    clock = {"k": 0}

    def drive(seconds: float, action: str) -> list:
        """Tick on from where the last call ended, the command re-sent every 0.4 s."""
        out = []
        for _ in range(round(seconds * ctl.cfg.force_rate_hz)):
            now = round(clock["k"] * 1e9 / ctl.cfg.force_rate_hz)
            if clock["k"] % 20 == 0:
                out += ctl.handle(keys.COMMAND, Command(
                    robot="r1", stamp_ns=now, seq=clock["k"], action=action, reason="test",
                    speed_scale=1.0 if action == "continue" else 0.5, force_limit_n=30.0, valid_for_s=1.0))
            out += ctl.tick(now)
            clock["k"] += 1
        return out

    drive(1.0, "continue")
    drive(9.0, "abort")  # aborted in its first segment, backed off, home: held there
    assert ctl.phase == "home" and ctl.episode == 0
    held = drive(10.0, "abort")
    assert ctl.phase == "home" and ctl.episode == 0 and not [m for t, m in held if t == keys.TRAJECTORY]
    drive(3.0, "continue")
    assert ctl.episode == 1 and ctl.phase == "dressing"  # stay_home = 0: the next attempt at once


def test_before_its_first_tick_the_controller_says_nothing() -> None:
    """It has no time yet: a command or a lost adapter then publishes no state stamped 0 (a
    receiver would refuse it as years behind its clock); the first tick says the state, stamped."""
    ctl = controller(scenario(snag=0.0), seed=1)
    go = Command(robot="r1", stamp_ns=5 * 10**18, seq=1, action="continue", reason="test", speed_scale=1.0,
                 force_limit_n=30.0, valid_for_s=1.0)
    assert ctl.handle(keys.COMMAND, go) == [] and ctl.dependency("adapter", False, 0) == []
    first = [m for t, m in ctl.tick(5 * 10**18) if t == keys.CONTROLLER_STATE]
    assert [m.stamp_ns for m in first] == [5 * 10**18]
