"""Fixtures shared by the tests that talk Zenoh on loopback: a router on a free port, and a client.
And BLAS at one thread, as in every radrv process (``radrv.threads``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from radrv.threads import one_blas_thread

one_blas_thread()  # as the radrv command does, before any test imports numpy


@pytest.fixture
def endpoint() -> Iterator[str]:
    """An embedded Zenoh router on a free loopback port, for one test."""
    from radrv.runtime.router import Router, free_tcp_endpoint

    ep = free_tcp_endpoint()
    with Router([ep]):
        yield ep


@pytest.fixture
def client(endpoint: str) -> Iterator[Any]:
    """A Zenoh client session of that router."""
    import zenoh
    from radrv.runtime.service import zenoh_config

    session = zenoh.open(zenoh_config("client", [endpoint]))
    yield session
    session.close()
