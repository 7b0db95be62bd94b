"""Safe when parts die: a service of ``radrv up`` killed or hung, and the time until the controller
is in safe mode (compliant), measured against the loss of the service's liveliness token.

The session runs the nominal scenario with the paper's guard (``--config paper-guard``), under which
the robot dresses at nominal speed; a watcher on the router sees the controller's state and the
tokens. The adapter depends on observer, estimator and verifier; the controller on the adapter.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for radrv up")

from radrv.cli.up import PER_ROBOT_SERVICES  # noqa: E402
from radrv.runtime import keys  # noqa: E402
from radrv.runtime.messages import ControllerState, decode  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import LEASE_MS  # noqa: E402
from upsession import child, connect, log_of, records, up_session, wait_services  # noqa: E402

KILL_BOUND_S = 0.1  # the bound after the liveliness loss of a killed service
HANG_BOUND_S = LEASE_MS / 1000 + 0.5  # a hung one is found dead by its lease; then as a kill


class Watcher:
    """The controller's states and the services' tokens, stamped on arrival (monotonic)."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.states: list[tuple[float, ControllerState]] = []
        self.gone: dict[str, float] = {}
        self.subs = [
            session.declare_subscriber(keys.key("r1", keys.CONTROLLER_STATE), self._state),
            session.liveliness().declare_subscriber(keys.alive("r1", "*"), self._token, history=True)]

    def _state(self, sample: Any) -> None:
        msg = decode(sample.payload.to_bytes(), ControllerState)
        with self.lock:
            self.states.append((time.monotonic(), msg))

    def _token(self, sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            with self.lock:
                self.gone.setdefault(str(sample.key_expr).rsplit("/", 1)[-1], time.monotonic())

    def nominal_now(self) -> bool:
        with self.lock:
            return bool(self.states) and self.states[-1][1].speed_scale >= 1.0

    def first_safe_after(self, t: float) -> float | None:
        with self.lock:
            return next((at for at, m in self.states if at >= t and m.speed_scale < 1.0), None)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


@pytest.mark.parametrize("fault", [signal.SIGKILL, signal.SIGSTOP], ids=["kill", "hang"])
@pytest.mark.parametrize("service", ["observer", "estimator", "verifier", "adapter"])
def test_a_lost_dependency_puts_the_controller_in_safe_mode(tmp_path: Path, service: str,
                                                           fault: signal.Signals,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    pid = None
    with up_session(tmp_path, "--scenario", "nominal", "--config", "paper-guard") as up:
        watcher = Watcher(up.session)
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not watcher.nominal_now():
                time.sleep(0.1)
            assert watcher.nominal_now(), f"never at nominal speed; logs in {tmp_path}"
            time.sleep(1.0)  # steady at nominal speed
            assert watcher.nominal_now()
            pid = up.pids()[child(service)]
            faulted = time.monotonic()
            os.kill(pid, fault)
            end = faulted + HANG_BOUND_S + 3.0
            while time.monotonic() < end and (watcher.first_safe_after(faulted) is None or
                                              service not in watcher.gone):
                time.sleep(0.02)
            safe = watcher.first_safe_after(faulted)
            lost = watcher.gone.get(service)
            assert safe is not None and lost is not None, f"safe {safe}, lost {lost}; logs in {tmp_path}"
            print(f"{service} {fault.name}: token lost after {lost - faulted:.3f} s, controller safe "
                  f"{safe - faulted:.3f} s after the fault ({(safe - lost) * 1000:.0f} ms after the loss)")
            # safe at most KILL_BOUND_S after the loss (a hung adapter's last command may expire first)
            assert safe - lost <= KILL_BOUND_S
            assert safe - faulted <= (KILL_BOUND_S if fault == signal.SIGKILL else HANG_BOUND_S)
            watching = log_of(tmp_path / "logs", "controller" if service == "adapter" else "adapter")
            time.sleep(0.3)
            lost_logged = [r for r in records(watching) if r["event"] == "dependency_lost"]
            assert [r["dependency"] for r in lost_logged] == [service]
        finally:
            if pid is not None and fault == signal.SIGSTOP:
                os.kill(pid, signal.SIGCONT)
            watcher.close()


def test_the_loop_survives_a_router_restart_safe_in_between(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """The router killed under running services and started again: every service logs both, the
    controller went safe at the loss (its adapter's token went with the router), and the loop runs
    on by itself, back at nominal speed."""
    from radrv.cli.up import Launch, service_commands
    from radrv.runtime.supervise import Supervisor

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    endpoint = free_tcp_endpoint()
    router_cmd = [sys.executable, "-m", "radrv.cli", "router", "--listen", endpoint]
    (tmp_path / "logs").mkdir()
    sup = Supervisor(lambda *_a, **_k: None, tmp_path / "logs")
    session = watcher = None
    try:
        router = sup.start("router", router_cmd)
        session = connect(endpoint)
        for label, cmd in service_commands(["r1"], Launch(connect=endpoint, config="paper-guard",
                                                          scenario="nominal")):
            sup.start(label, cmd)
        assert wait_services(session, ["r1"])
        deadline = time.monotonic() + 60
        watcher = Watcher(session)
        while time.monotonic() < deadline and not watcher.nominal_now():
            time.sleep(0.1)
        assert watcher.nominal_now(), f"never at nominal speed; logs in {tmp_path}"
        router.kill()
        router.wait()
        time.sleep(2.0)
        restarted = time.monotonic()
        sup.start("router", router_cmd)
        while time.monotonic() < restarted + 40 and not (
                watcher.first_safe_after(restarted) and watcher.nominal_now()):
            time.sleep(0.1)
        assert watcher.first_safe_after(restarted) is not None  # compliant first, for the dwell
        assert watcher.nominal_now(), f"the loop did not come back to nominal speed; logs in {tmp_path}"
        for service in PER_ROBOT_SERVICES:
            events = [r["event"] for r in records(log_of(tmp_path / "logs", service))]
            assert "router_lost" in events and "router_back" in events, (service, events)
            assert events.index("router_lost") < events.index("router_back")
        controller = records(log_of(tmp_path / "logs", "controller"))
        lost = [r for r in controller if r["event"] == "dependency_lost"]
        router_lost = next(r for r in controller if r["event"] == "router_lost")
        assert lost and lost[0]["dependency"] == "adapter" and lost[0]["ts"] <= router_lost["ts"]
    finally:
        if watcher is not None:
            watcher.close()
        sup.stop()
        if session is not None:
            session.close()


def observed(estimate: Any) -> int:
    """Observations the estimate holds, each once: a dressing state's per speed mode, the others'
    (learnt at every speed alike, so in every mode the same) once."""
    from radrv.runtime.config import load_config
    from radrv.runtime.instance import instance_of, label

    dressing = {label(s) for s in instance_of(load_config()).dressing}
    first, *rest = estimate.modes
    return sum(first.observations.values()) + sum(n for b in rest for s, n in b.observations.items()
                                                   if s in dressing)


def test_a_killed_estimator_is_restarted_and_continues_from_its_beliefs(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Under ``radrv up`` the estimator keeps its beliefs in its state file (written before each
    estimate leaves); killed, it is restarted and its first estimate continues its last one."""
    from radrv.runtime.messages import Estimate

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    estimates: list[tuple[float, Estimate]] = []
    with up_session(tmp_path, "--speedup", "4", "--scenario", "snag_prone", "--state-dir",
                    str(tmp_path / "state")) as up:
        sub = up.session.declare_subscriber(keys.key("r1", keys.ESTIMATE), lambda s: estimates.append(
            (time.monotonic(), decode(s.payload.to_bytes(), Estimate))))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not estimates or estimates[-1][1].seq < 8):
            time.sleep(0.1)
        assert estimates and estimates[-1][1].seq >= 8, up.stderr.read_text()[-2000:]
        os.kill(up.pids()["estimator[all]"], signal.SIGKILL)
        killed = time.monotonic()
        last = [e for at, e in estimates if at < killed][-1]
        while time.monotonic() < killed + 30 and not [e for at, e in estimates if at > killed + 0.2]:
            time.sleep(0.1)
        after = [e for at, e in estimates if at > killed + 0.2]
        sub.undeclare()
        assert after, up.stderr.read_text()[-2000:]
        first = after[0]
        # the restored beliefs, published at once: the last estimate's observations (not the priors'
        # zero), the sequence going on; or, killed between saving an estimate and publishing it,
        # that estimate's (one observation more, one sequence number skipped, never repeated)
        skipped = first.seq - last.seq - 1
        assert skipped in (0, 1), (last, first)
        assert observed(first) == observed(last) + skipped
        assert all(first.belief(b.mode).observations[s] >= n
                   for b in last.modes for s, n in b.observations.items())
        assert observed(last) > 0
        events = [(r["event"], r.get("child")) for r in records(up.stderr)]
        assert ("child_restarting", "estimator[all]") in events
