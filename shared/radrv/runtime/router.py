"""A Zenoh router opened from Python: enough for a laptop or a test, no zenohd needed.

It loads no plugins (no REST API); services are its clients, so every message passes through it and
any Zenoh tool connected to it can watch ``rad/**``.
"""

from __future__ import annotations

import socket
from collections.abc import Mapping, Sequence
from typing import Any

from radrv.runtime.service import DEFAULT_ENDPOINT, zenoh_config, zenoh_reason


class Router:
    """A router session; use as a context manager or ``open()`` / ``close()``."""

    def __init__(self, listen: Sequence[str] = (DEFAULT_ENDPOINT,), connect: Sequence[str] = (), *,
                 settings: Mapping[str, Any] | None = None) -> None:
        """``settings``: more configuration entries (path: value), e.g. a secured router's
        (``radrv.runtime.identity.router_settings``)."""
        self.listen = list(listen) or [DEFAULT_ENDPOINT]
        self.connect = list(connect)
        self.settings = dict(settings or {})
        self.session: Any = None

    def open(self) -> Router:
        import zenoh

        conf = zenoh_config("router", self.connect, self.listen, self.settings)
        try:
            self.session = zenoh.open(conf)
        except zenoh.ZError as err:
            reason = zenoh_reason(err)
            raise ConnectionError(f"cannot start a Zenoh router on {self.listen}: {reason}") from err
        return self

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    def __enter__(self) -> Router:
        return self.open()

    def __exit__(self, *_exc: object) -> None:
        self.close()


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A loopback endpoint on a port nobody uses now (tests, demos and benches must not clash)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return f"tcp/{host}:{sock.getsockname()[1]}"
