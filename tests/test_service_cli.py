"""``radrv <service>`` and ``radrv router`` as a user meets them: one-line errors, clean signals."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

zenoh = pytest.importorskip("zenoh", reason="eclipse-zenoh is needed for the services")

from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import zenoh_config  # noqa: E402


def radrv(*args: str, timeout: float = 30) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "radrv.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize(("args", "message"), [
    (("observer", "--robot", "a/b"), "robot id 'a/b' must be letters, digits"),
    (("estimator", "--connect", "tcp/127.0.0.1:1"), "cannot open a Zenoh session (client, connect "
                                                    "['tcp/127.0.0.1:1']"),
    (("controller", "--scenario", "no_such_scenario"), "scenario 'no_such_scenario'"),
    (("controller", "--rate", "0"), "--rate must be positive"),
])
def test_user_errors_are_one_line(args: tuple[str, ...], message: str) -> None:
    done = radrv(*args)
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f"radrv {args[0]}: error: ") and message in line
    assert "Traceback" not in done.stderr and ".cargo" not in line


def test_router_serves_clients_and_stops_on_sigterm() -> None:
    endpoint = free_tcp_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "radrv.cli", "router", "--listen", endpoint],
                              stderr=subprocess.PIPE, text=True)
    try:
        a = b = None
        deadline = time.monotonic() + 20
        while a is None and time.monotonic() < deadline:
            try:
                a = zenoh.open(zenoh_config("client", [endpoint]))
            except zenoh.ZError:
                time.sleep(0.1)
        assert a is not None
        b = zenoh.open(zenoh_config("client", [endpoint]))
        got: list[bytes] = []
        b.declare_subscriber("rad/**", lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.3)
        a.put("rad/t/x/y", b"routed")
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == [b"routed"]  # two clients talk through the Python router
        a.close()
        b.close()
        router.send_signal(signal.SIGTERM)
        assert router.wait(timeout=10) == 0
        router_log = router.stderr.read()
        events = [json.loads(line)["event"] for line in router_log.splitlines()]
        # the signal may be noted while the router still opens (zenoh.open can return late)
        assert sorted(events[:2]) == ["signal", "started"] and events[2:] == ["stopped"], router_log
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()


def test_busy_router_port_is_one_line_error() -> None:
    from radrv.runtime.router import Router

    endpoint = free_tcp_endpoint()
    with Router([endpoint]):
        done = radrv("router", "--listen", endpoint)
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith("radrv router: error: cannot start a Zenoh router")
    assert "Address already in use" in line
    assert ".rs:" not in line
