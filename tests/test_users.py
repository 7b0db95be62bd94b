"""``--user ID``: a person's beliefs kept from one session to the next (``[estimator] users_dir``).

Every test keeps the people's files in a temporary ``users_dir`` of a temporary configuration file:
none reads or writes the real home.
"""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from radrv.cli import main
from radrv.cli.evaluate_policy import evaluate
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import SPEED_MODES, Estimate, Transition, encode
from radrv.services.pipeline import ClosedLoop, Options, Pipeline


@pytest.fixture
def config(tmp_path: Path) -> Path:
    """A configuration whose people's beliefs live in ``tmp_path / "users"``."""
    path = tmp_path / "radrv.toml"
    path.write_text(f'[estimator]\nusers_dir = "{tmp_path / "users"}"\n')
    return path


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """``radrv ARGV`` fails with one line on stderr: that line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    [line] = err.strip().splitlines()
    assert line.startswith(f"radrv {argv[0]}: error: ") and "Traceback" not in err
    return line


# -- the live estimator ---------------------------------------------------------------------------


def start(endpoint: str, config: Path, user: str) -> subprocess.Popen[str]:
    cmd = ["estimator", "--robot", "r1", "--connect", endpoint, "--config", str(config), "--user", user]
    return subprocess.Popen([sys.executable, "-m", "radrv.cli", *cmd], stderr=subprocess.DEVNULL, text=True)


def state(session: Any, seq: int | None = None, timeout_s: float = 20) -> dict[str, Any]:
    """The estimator's snapshot, once it has published estimate ``seq`` (any, if ``None``)."""
    from radrv.runtime.service import query_state

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        answer = query_state(session, "r1", "estimator", timeout_s=0.5)
        if answer is not None and (seq is None or answer["snapshot"]["seq"] > seq):
            return answer["snapshot"]
        time.sleep(0.05)
    raise AssertionError(f"the estimator did not answer (after estimate {seq})")


def dress(session: Any, steps: list[tuple[int, str]]) -> None:
    """Transitions out of s0 (to ``dst``, at a speed mode), stamped now (the service refuses what is far
    from its clock)."""
    for seq, (dst, mode) in enumerate(steps):
        session.put(keys.key("r1", keys.TRANSITION), encode(Transition(
            robot="r1", stamp_ns=time.time_ns(), seq=seq, src=0, dst=dst, src_name="dressingProcess",
            dst_name="x", cause="test", mode=mode)))


def counts(snap: dict[str, Any]) -> dict[str, int]:
    return {mode: snap["beliefs"][mode]["s0"]["count"] for mode in SPEED_MODES}


def test_a_persons_beliefs_go_on_in_their_next_session(tmp_path: Path, config: Path, endpoint: str,
                                                       client: Any) -> None:
    """The estimator of ``--user alice`` writes her beliefs to users_dir/alice.json as it learns; the
    next one of alice starts from them (each mode's estimates as they were, the sequence continued)
    and adds to them."""
    store = tmp_path / "users" / "alice.json"
    first = [(0, "nominal"), (0, "nominal"), (1, "nominal"), (0, "compliant")]
    second = [(1, "nominal"), (0, "compliant"), (0, "compliant")]
    proc = start(endpoint, config, "alice")
    try:
        assert state(client, seq=0)["seq"] == 1  # a new person: the priors, published at once
        dress(client, first)
        deadline = time.monotonic() + 10
        while sum(counts(before := state(client)).values()) < len(first):
            assert time.monotonic() < deadline, before
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        saved = json.loads(store.read_text())
        assert saved["beliefs"] == before["beliefs"] and saved["shared"] == before["shared"]
        assert counts(saved) == {"nominal": 3, "compliant": 1}

        proc = start(endpoint, config, "alice")
        resumed = state(client, seq=saved["seq"])  # the next estimate: the beliefs as they were
        assert resumed["seq"] == saved["seq"] + 1
        assert resumed["params"] == saved["params"] and resumed["beliefs"] == saved["beliefs"]
        dress(client, second)
        deadline = time.monotonic() + 10
        while sum(counts(after := state(client)).values()) < len(first) + len(second):
            assert time.monotonic() < deadline, after
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        final = json.loads(store.read_text())
        assert counts(final) == {"nominal": 3 + 1, "compliant": 1 + 2}  # both sessions' evidence
        assert final["seq"] == saved["seq"] + 1 + len(second)  # one estimate per observation
        assert final["params"]["nominal"]["P2"] > saved["params"]["nominal"]["P2"]  # a second snag
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
    assert sorted(p.name for p in store.parent.iterdir()) == ["alice.json"]  # nothing left behind


def test_the_estimator_refuses_what_user_cannot_go_with(capsys: pytest.CaptureFixture[str],
                                                        config: Path, tmp_path: Path) -> None:
    base = ["estimator", "--config", str(config), "--connect", "tcp/127.0.0.1:1"]
    line = one_line_error(capsys, [*base, "--user", "alice", "--state", str(tmp_path / "s.json")])
    assert "--user keeps the estimator's state in" in line and "not with --state" in line
    line = one_line_error(capsys, [*base, "--user", "alice", "--state-dir", str(tmp_path)])
    assert "not with --state or --state-dir" in line
    line = one_line_error(capsys, [*base, "--user", "a", "--robots", "r1,r2"])
    assert "one robot, not --robots r1,r2" in line
    assert "not --robots r1,*" in one_line_error(capsys, [*base, "--user", "a", "--robots", "r1,*"])
    assert "not with --replica" in one_line_error(capsys, [*base, "--user", "a", "--replica", "1"])
    assert not (tmp_path / "users").exists()  # nothing was made for a refused command
    for command in (["observer"], ["verifier"], ["adapter"]):  # the estimator's flag only
        with pytest.raises(SystemExit):
            main([*command, "--user", "alice"])
    capsys.readouterr()


@pytest.mark.parametrize("bad", ["a/b", "../alice", "al ice", "alice.json", ""])
def test_a_bad_user_id_is_one_line(capsys: pytest.CaptureFixture[str], config: Path, bad: str) -> None:
    message = f"--user: user id {bad!r} must be letters, digits, '_' or '-'"
    for argv in (["estimator", "--connect", "tcp/127.0.0.1:1"], ["evaluate", "--sessions", "1"],
                 ["up"], ["demo"]):
        assert one_line_error(capsys, [*argv, "--config", str(config), "--user", bad]).endswith(message)


@pytest.mark.parametrize(("text", "why"), [
    ("{not json", "Expecting property name"),
    ("[]", "list indices must be integers"),
    ('{"beliefs": {}}', "no 'nominal'"),
])
def test_a_broken_store_is_one_line_naming_it(capsys: pytest.CaptureFixture[str], config: Path,
                                              tmp_path: Path, text: str, why: str) -> None:
    store = tmp_path / "users" / "bob.json"
    store.parent.mkdir()
    store.write_text(text)
    expected = f"state file {store}: cannot restore the estimator's state: "
    for argv in (["estimator", "--connect", "tcp/127.0.0.1:1"], ["evaluate", "--sessions", "1"],
                 ["up"], ["demo"]):
        line = one_line_error(capsys, [*argv, "--config", str(config), "--user", "bob"])
        assert expected in line and why in line, line
    assert store.read_text() == text  # left as it was


def test_beliefs_out_of_bounds_do_not_restore(capsys: pytest.CaptureFixture[str], config: Path,
                                              tmp_path: Path) -> None:
    """A store edited by hand into nonsense (a negative count) is refused, not learnt from."""
    pipeline = Pipeline(load_config(config))
    snap = pipeline.estimator("r1").snapshot()
    snap["beliefs"]["nominal"]["s0"]["count"] = -3
    store = tmp_path / "users" / "carol.json"
    store.parent.mkdir()
    store.write_text(json.dumps(snap))
    line = one_line_error(capsys, ["evaluate", "--config", str(config), "--user", "carol"])
    assert f"state file {store}" in line and "beliefs.nominal.s0: need a count >= 0" in line


# -- up and demo ------------------------------------------------------------------------------------


def test_up_gives_the_estimator_the_person_and_not_the_state_dir() -> None:
    from radrv.cli.up import Launch, service_commands

    launch = Launch(connect="tcp/127.0.0.1:1", state_dir="/tmp/state", user="alice")
    cmds = dict(service_commands(["r1"], launch))
    assert list(cmds) == ["controller[r1]", "observer[all]", "estimator[r1]", "verifier[all]", "adapter[all]"]
    estimator = cmds["estimator[r1]"]
    assert estimator[estimator.index("--robot") + 1] == "r1" and "--robots" not in estimator
    assert estimator[estimator.index("--user") + 1] == "alice"
    assert "--state" not in estimator and "--state-dir" not in estimator
    for name in ("observer[all]", "adapter[all]"):  # the others keep their state as ever
        assert cmds[name][cmds[name].index("--state-dir") + 1] == "/tmp/state" and "--user" not in cmds[name]
    without = dict(service_commands(["r1"], Launch(connect="tcp/127.0.0.1:1", state_dir="/tmp/state")))
    assert "estimator[all]" in without and "--user" not in without["estimator[all]"]


def test_up_and_demo_refuse_a_person_on_several_robots(capsys: pytest.CaptureFixture[str],
                                                       config: Path) -> None:
    for command in ("up", "demo"):
        alice = [command, "--config", str(config), "--user", "alice"]
        line = one_line_error(capsys, [*alice, "--robots", "2"])
        assert line.endswith("--user is the beliefs of the one person a robot dresses: not with --robots 2")
        line = one_line_error(capsys, [*alice, "--replicas", "2"])
        assert line.endswith("--user is kept by one estimator: not with --replicas 2")


# -- evaluate ---------------------------------------------------------------------------------------


def recorded_loops(monkeypatch: pytest.MonkeyPatch) -> list[tuple[ClosedLoop, Any]]:
    """Every closed loop made from now on, recorded (its messages in ``bus.log``), with the beliefs it
    was given."""
    made: list[tuple[ClosedLoop, Any]] = []
    real = Pipeline.closed_loop

    def closed_loop(self: Pipeline, *args: Any, **kwargs: Any) -> ClosedLoop:
        loop = real(self, *args, **{**kwargs, "record": True})
        made.append((loop, kwargs.get("beliefs")))
        return loop

    monkeypatch.setattr(Pipeline, "closed_loop", closed_loop)
    return made


def first_estimate(loop: ClosedLoop) -> Estimate:
    return next(msg for topic, msg in loop.bus.log if topic == keys.ESTIMATE)


def test_evaluate_chains_a_persons_sessions(monkeypatch: pytest.MonkeyPatch) -> None:
    """Session i's estimator starts from session i-1's final beliefs: its first estimate is the last
    one's beliefs, the sequence continued, and the evidence grows."""
    pipeline = Pipeline(load_config(), Options(policy="fixed", scenario="snag_prone", confidences=False,
                                               rate_hz=50.0))
    loops = recorded_loops(monkeypatch)
    chained = evaluate(pipeline, 3, 5, 2, workers=4, person=True)
    assert [beliefs is None for _, beliefs in loops] == [True, False, False]  # the first: the priors
    assert first_estimate(loops[0][0]).seq == 0
    for (before, _), (after, given) in itertools.pairwise(loops):
        last = before.estimator.snapshot()
        assert given == last
        estimate = first_estimate(after)
        assert estimate.seq == last["seq"]
        assert {b.mode: b.params for b in estimate.modes} == last["params"]
        assert {b.mode: b.observations["s0"] for b in estimate.modes} == counts(last)
        grown = counts(after.estimator.snapshot())  # the evidence of both sessions
        assert all(grown[m] >= counts(last)[m] for m in SPEED_MODES) and grown != counts(last)
    # without a person, each session starts afresh from the priors, as ever
    loops.clear()
    fresh = evaluate(pipeline, 3, 5, 2, workers=1)
    assert all(beliefs is None and first_estimate(loop).seq == 0 for loop, beliefs in loops)
    assert set(fresh) == set(chained)


def test_evaluate_user_starts_from_the_store_and_never_writes_it(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, config: Path,
        tmp_path: Path) -> None:
    # dave's beliefs: those at the end of a session of his
    cfg = load_config(config)
    loop = Pipeline(cfg, Options(policy="fixed", scenario="snag_prone", confidences=False,
                                 rate_hz=50.0)).closed_loop("eval", 99)
    loop.run(2)
    store = tmp_path / "users" / "dave.json"
    store.parent.mkdir()
    store.write_text(json.dumps(loop.estimator.snapshot()))
    written = store.stat().st_mtime_ns, store.read_bytes()
    argv = ["evaluate", "--config", str(config), "--scenario", "snag_prone", "--policy", "fixed",
            "--sessions", "2", "--episodes", "1", "--seed", "3", "--json"]
    loops = recorded_loops(monkeypatch)
    outputs = []
    for workers in ("1", "3"):  # one person's sessions run in order, whatever the workers
        assert main([*argv, "--user", "dave", "--workers", workers]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    assert outputs[0] == outputs[1] and outputs[0]["user"] == "dave"
    first, second = loops[0][0], loops[1][0]
    assert loops[0][1] == json.loads(store.read_text())  # from dave's beliefs ...
    assert first_estimate(first).seq == loop.estimator.seq
    assert {b.mode: b.params for b in first_estimate(first).modes} == loop.estimator.snapshot()["params"]
    assert loops[1][1] == first.estimator.snapshot()  # ... then from the session before
    assert {b.mode: b.params for b in first_estimate(second).modes} == first.estimator.snapshot()["params"]
    assert (store.stat().st_mtime_ns, store.read_bytes()) == written  # read, never written
    assert sorted(p.name for p in store.parent.iterdir()) == ["dave.json"]
    # a person without a file yet starts from the priors, and gets none
    loops.clear()
    assert main([*argv, "--user", "erin"]) == 0
    assert json.loads(capsys.readouterr().out)["user"] == "erin"
    assert loops[0][1] is None and loops[1][1] is not None
    assert not (tmp_path / "users" / "erin.json").exists()
    # the table says whose sessions they were
    assert main([*argv[:-1], "--user", "erin"]) == 0
    assert "2 sessions of user erin, in order," in capsys.readouterr().out
    assert one_line_error(capsys, [*argv, "--user", "dave", "--calibration"]).endswith(
        "--calibration runs sessions of its own: not with --user")


def test_seconds_of_an_earlier_session_age_nothing() -> None:
    """With ``time_unit = "seconds"`` a person's next session has a clock of its own (evaluate's starts
    at 0 again): its first observations follow the earlier ones at once, and are not refused as
    earlier than them."""
    cfg = load_config()
    import msgspec

    cfg = msgspec.structs.replace(cfg, estimator=msgspec.structs.replace(cfg.estimator, time_unit="seconds"))
    pipeline = Pipeline(cfg)
    step = lambda t: Transition(robot="r1", stamp_ns=t, seq=0, src=0, dst=0,  # noqa: E731
                                src_name="dressingProcess", dst_name="x", cause="test")
    before = pipeline.estimator("r1")
    for t_s in (100, 101):
        before.handle(keys.TRANSITION, step(t_s * 10**9))
    snap = before.snapshot()
    plain = pipeline.estimator("r1")
    plain.restore(snap)  # a restart within a session: its clock goes on
    with pytest.raises(ValueError, match="before the previous one"):
        plain.handle(keys.TRANSITION, step(10**9))
    person = pipeline.estimator("r1", carry_over=True)
    person.restore(snap)
    person.handle(keys.TRANSITION, step(10**9))
    belief = person.beliefs["nominal"][0]
    assert belief.count == 3 and belief.last_t == 1.0
    # no ageing across the sessions: the two earlier observations as at the end of theirs, plus one
    assert belief.weight == pytest.approx(snap["beliefs"]["nominal"]["s0"]["weight"] + 1)
