"""``radrv credentials``: a directory of identities the secured router accepts; rotation renews one
user and no other; every bad file or endpoint is one clear line."""

from __future__ import annotations

import shutil
import stat
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh", reason="the secured router checks the identities")

from radrv.cli import main  # noqa: E402
from radrv.errors import RadrvError  # noqa: E402
from radrv.runtime.identity import Identity, endpoint_host, read_identity, tls_endpoint  # noqa: E402
from radrv.runtime.router import free_tcp_endpoint  # noqa: E402
from radrv.runtime.service import open_session  # noqa: E402
from radrv.services.access import USERS, secured_router  # noqa: E402


def connects(directory: Path, identity: Identity) -> bool:
    endpoint = tls_endpoint(free_tcp_endpoint())
    with secured_router(directory, [endpoint]):
        try:
            open_session("client", [endpoint], [], identity).close()
        except ConnectionError:
            return False
    return True


def saved(identity: Identity, where: Path) -> Identity:
    """A copy of an identity's files, as a thief (or a service not yet restarted) keeps them."""
    where.mkdir()
    copies = {name: where / getattr(identity, name).name for name in ("ca", "certificate", "private_key")}
    for name, copy in copies.items():
        shutil.copy(getattr(identity, name), copy)
    return Identity(identity.user, identity.password, **copies)


def test_made_private_and_rotated_one_user_at_a_time(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "credentials"
    assert main(["credentials", str(d)]) == 0
    assert "made " + ", ".join(USERS) in capsys.readouterr().out
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    for secret in ["ca.key", "router.key", "users.txt", *(f"{u}.key" for u in USERS),
                   *(f"{u}.credentials" for u in USERS)]:
        assert stat.S_IMODE((d / secret).stat().st_mode) == 0o600, secret
    old_observer = saved(read_identity(d / "observer.credentials"), tmp_path / "old")
    adapter = read_identity(d / "adapter.credentials")
    assert connects(d, old_observer) and connects(d, adapter)
    # a second run would silently invalidate every deployed identity: refused
    assert main(["credentials", str(d)]) == 2
    assert "already holds credentials" in capsys.readouterr().err
    assert main(["credentials", str(d), "--rotate", "observer"]) == 0
    new_observer = read_identity(d / "observer.credentials")
    assert new_observer.password != old_observer.password
    assert not connects(d, old_observer)  # neither the old password nor the old certificate
    assert not connects(d, Identity("observer", old_observer.password, new_observer.ca,
                                    new_observer.certificate, new_observer.private_key))
    assert connects(d, new_observer) and connects(d, adapter)  # the others keep working


def test_bad_credentials_and_endpoints_are_one_line_naming_the_place(tmp_path: Path) -> None:
    d = tmp_path / "credentials"
    main(["credentials", str(d)])
    bad = tmp_path / "bad.credentials"
    bad.write_text('user = "observer"\npassword = ""\n')
    with pytest.raises(RadrvError, match=rf"{bad}: credentials need a non-empty string 'password'"):
        read_identity(bad)
    bad.write_text((d / "observer.credentials").read_text())  # its files are not next to it
    with pytest.raises(RadrvError, match=r"bad.credentials: ca .*ca.pem does not exist"):
        read_identity(bad)
    bad.write_text("user = \n")
    with pytest.raises(RadrvError, match=rf"{bad}: "):
        read_identity(bad)
    with pytest.raises(RadrvError, match="cannot read credentials"):
        read_identity(tmp_path / "missing.credentials")
    with pytest.raises(RadrvError, match=r"secured sessions use tls/ endpoints, not tcp/127\.0\.0\.1:7447"):
        secured_router(d, ["tcp/127.0.0.1:7447"])
    with pytest.raises(RadrvError, match=r"no router\.pem"):
        secured_router(tmp_path, ["tls/127.0.0.1:7447"])
    assert main(["router", "--secure", str(tmp_path / "nowhere")]) == 2
    assert main(["credentials", str(d), "--rotate", "observer", "--replace"]) == 2


def test_endpoint_hosts() -> None:
    assert endpoint_host("tls/127.0.0.1:7447") == "127.0.0.1"
    assert endpoint_host("tls/[::1]:7447") == "::1"
    assert endpoint_host("tls/router:7447#iface=eth0") == "router"
    assert tls_endpoint("tcp/0.0.0.0:7447") == "tls/0.0.0.0:7447" and tls_endpoint("tls/x:1") == "tls/x:1"
