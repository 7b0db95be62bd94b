"""A secured deployment's credentials directory, and the identity each client reads from it.

Made by ``radrv credentials DIR`` (or for one session by ``radrv up --secure``)::

    ca.pem, ca.key           the certificate authority (ca.key only signs: keep it off the robot)
    router.pem, router.key   the router's TLS server certificate, for the hosts clients connect to
    users.txt                user:password per line: the router's dictionary
    <user>.pem, <user>.key   the user's client certificate (mutual TLS); its common name is the user
    <user>.credentials       the user's identity (TOML): user, password and the three files it uses

A client authenticates twice: its certificate in the TLS handshake, its password in Zenoh's
user/password exchange; the router's access rules ask for both to name the same user. Keys and
credentials are readable by their owner only.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from radrv.errors import RadrvError
from radrv.tomlfile import read_toml

# What clients may connect to: loopback, and the router's name in docker-compose
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1", "router")
DEFAULT_DAYS = 90
TLS = "tls/"
ROUTER = "router"
USERS_FILE = "users.txt"
ROUTER_CONFIG = "router.json5"


@dataclass(frozen=True)
class Identity:
    """Who a client is to a secured router."""

    user: str
    password: str
    ca: Path  # the authority the router's certificate must be signed by
    certificate: Path  # the client's own, for mutual TLS
    private_key: Path

    def settings(self) -> dict[str, Any]:
        """Zenoh configuration entries (path: value) that authenticate a client as this user."""
        return {"transport/auth/usrpwd/user": self.user, "transport/auth/usrpwd/password": self.password,
                **_tls(self.ca), "transport/link/tls/connect_certificate": str(self.certificate),
                "transport/link/tls/connect_private_key": str(self.private_key)}


def _tls(ca: Path) -> dict[str, Any]:
    return {"transport/link/tls/root_ca_certificate": str(ca), "transport/link/tls/enable_mtls": True}


def read_identity(path: str | Path | None) -> Identity | None:
    """The identity in a ``<user>.credentials`` file (its file names relative to it); ``None``
    without one. Every error names the file and the entry."""
    if path is None:
        return None
    path = Path(path)
    table = read_toml(path, "credentials")
    fields = {}
    for name in ("user", "password", "ca", "certificate", "private_key"):
        value = table.get(name)
        if not isinstance(value, str) or not value:
            raise RadrvError(f"{path}: credentials need a non-empty string '{name}' (radrv credentials "
                             "writes them)")
        fields[name] = value
    files = {name: path.parent / fields[name] for name in ("ca", "certificate", "private_key")}
    for name, file in files.items():
        if not file.is_file():
            raise RadrvError(f"{path}: {name} {file} does not exist")
    return Identity(fields["user"], fields["password"], **files)


def check_tls_endpoints(endpoints: Sequence[str], who: str) -> None:
    """A secured session speaks TLS only: a ``tcp/`` endpoint would carry passwords in the clear."""
    plain = [e for e in endpoints if not e.startswith(TLS)]
    if plain:
        raise RadrvError(f"{who}: secured sessions use tls/ endpoints, not {', '.join(plain)} "
                         f"(e.g. {TLS}{plain[0].partition('/')[2] or '127.0.0.1:7447'})")


def tls_endpoint(endpoint: str) -> str:
    """The TLS endpoint at the address of a ``tcp/`` one."""
    return TLS + endpoint.removeprefix("tcp/") if endpoint.startswith("tcp/") else endpoint


def endpoint_host(endpoint: str) -> str:
    """The host of ``proto/host:port`` (an IPv6 address without its brackets)."""
    address = endpoint.partition("/")[2].partition("#")[0].partition("?")[0]
    return address.rpartition(":")[0].strip("[]") or address


def router_settings(directory: Path, access: Mapping[str, Any], relative: bool = False) -> dict[str, Any]:
    """The secured router's configuration entries: its TLS certificate, mutual TLS, the users'
    dictionary and the access rules. ``relative``: file names as seen from ``directory`` (a router
    started there, as the compose router is)."""
    def place(name: str) -> str:
        if relative:
            return name
        if not (directory / name).is_file():
            raise RadrvError(f"{directory}: no {name} (radrv credentials DIR makes the directory)")
        return str(directory / name)

    return {"transport/link/tls/listen_certificate": place(f"{ROUTER}.pem"),
            "transport/link/tls/listen_private_key": place(f"{ROUTER}.key"),
            **_tls(Path(place("ca.pem"))),
            "transport/auth/usrpwd/dictionary_file": place(USERS_FILE),
            "access_control": dict(access)}


def write_router_config(directory: Path, access: Mapping[str, Any], listen: Sequence[str]) -> Path:
    """``router.json5``: the whole configuration of a secured ``zenohd`` (as docker-compose runs it,
    from the credentials directory), equal to what ``radrv router --secure`` opens."""
    check_tls_endpoints(listen, "router")
    conf: dict[str, Any] = {"mode": "router", "listen": {"endpoints": list(listen)},
                            "scouting": {"multicast": {"enabled": False}}}
    for path, value in router_settings(directory, access, relative=True).items():
        *parents, leaf = path.split("/")
        node = conf
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    out = directory / ROUTER_CONFIG
    out.write_text("// made by radrv credentials: the secured router's configuration (docs/security.md)\n"
                   + json.dumps(conf, indent=2) + "\n")
    return out


def _private(path: Path, text: str) -> None:
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(text)


def _passwords(directory: Path) -> dict[str, str]:
    users = directory / USERS_FILE
    lines = users.read_text().splitlines() if users.exists() else []
    return dict(line.split(":", 1) for line in lines if ":" in line)


def issue(directory: Path, users: Sequence[str], hosts: Sequence[str] = DEFAULT_HOSTS,
          days: int = DEFAULT_DAYS, rotate: Sequence[str] = (), replace: bool = False) -> dict[str, Path]:
    """Make the credentials directory: a new authority, router certificate and identity for every
    user (``replace``: even where there are some, which then stop working). ``rotate``: in an
    existing directory, new passwords and certificates for those users only (the authority and
    everyone else's stay valid). Returns each user's credentials file."""
    from radrv.runtime import certificates

    if days < 1:
        raise RadrvError("certificates must be valid for at least one day")
    ca = (directory / "ca.pem", directory / "ca.key")
    if rotate:
        unknown = sorted(set(rotate) - set(users))
        if unknown:
            raise RadrvError(f"cannot rotate {', '.join(unknown)}: the users are {', '.join(users)}")
        if not all(p.exists() for p in ca):
            raise RadrvError(f"{directory}: no certificate authority to rotate with (make the directory "
                             "first: radrv credentials DIR)")
    else:
        if ca[0].exists() and not replace:
            raise RadrvError(f"{directory} already holds credentials: --rotate USER renews some, --replace "
                             "makes all anew (the old ones stop working)")
        directory.mkdir(parents=True, exist_ok=True)
        certificates.make_ca(*ca, days)
        certificates.issue(ca, ROUTER, directory / f"{ROUTER}.pem", directory / f"{ROUTER}.key", days, hosts)
    directory.chmod(0o700)
    passwords = _passwords(directory) if rotate else {}
    files = {}
    for user in users:
        files[user] = directory / f"{user}.credentials"
        if rotate and user not in rotate:
            continue
        passwords[user] = secrets.token_urlsafe(24)
        certificates.issue(ca, user, directory / f"{user}.pem", directory / f"{user}.key", days)
        _private(files[user], f'user = "{user}"\npassword = "{passwords[user]}"\nca = "ca.pem"\n'
                              f'certificate = "{user}.pem"\nprivate_key = "{user}.key"\n')
    _private(directory / USERS_FILE, "".join(f"{user}:{passwords[user]}\n" for user in users))
    return files
