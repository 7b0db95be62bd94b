"""The verifier's compiled artifacts travel inside the recording, as zstd-compressed MCAP attachments.

A recording is reproducible bit for bit only with the artifacts it was made with: re-compiling may
change the last bits of the closed forms, and the shipped model or properties may have changed
since. ``replay --check`` therefore builds its verifier on the recording's own artifacts, when the
recording carries them (one per role: the requirements, and the what-if choices).
"""

from __future__ import annotations

from pathlib import Path

import zstandard

from radrv.errors import RadrvError
from radrv.record.reader import Recording
from radrv.record.writer import SessionWriter
from radrv.runtime.artifact_source import ARTIFACT_SUFFIX, cached_path, properties_by_role
from radrv.runtime.config import Config

PREFIX = "verifier/"
SUFFIX = ARTIFACT_SUFFIX
MEDIA_TYPE = "application/zstd"
ROLES = ("requirements", "what_if")
MAX_ARTIFACT = 256 * 1024 * 1024  # bytes an attachment may decompress to (a shipped one: ~1 MB)


def artifact_paths(config: Config) -> dict[str, Path]:
    """The artifact file a verifier with ``config`` uses for each role, where it exists now."""
    section = config.verifier
    found: dict[str, Path] = {}
    if section.artifact and Path(section.artifact).is_file():
        found["requirements"] = Path(section.artifact)
    for role, props in properties_by_role(section).items():
        try:
            path = cached_path(config, props)
        except (RadrvError, OSError):  # a broken model or properties path: the verifier says so
            continue
        if path.is_file():
            found.setdefault(role, path)
    return found


def attach_artifacts(writer: SessionWriter, config: Config, log_time_ns: int) -> list[str]:
    """Attach the artifacts the configuration uses that exist now; returns the attachment names."""
    names = []
    for role, path in artifact_paths(config).items():
        name = f"{PREFIX}{role}{SUFFIX}"
        writer.attach(name, MEDIA_TYPE, zstandard.compress(path.read_bytes()), log_time_ns)
        names.append(name)
    return names


def unpack_artifacts(rec: Recording, into: Path) -> dict[str, Path]:
    """Write the recording's artifacts to ``into``; their paths by role (empty when it has none)."""
    out: dict[str, Path] = {}
    for att in rec.attachments():
        role = att.name.removeprefix(PREFIX).removesuffix(SUFFIX)
        if att.name.startswith(PREFIX) and role in ROLES:
            into.mkdir(parents=True, exist_ok=True)
            out[role] = into / f"{role}{SUFFIX}"
            try:
                data = zstandard.decompress(att.data, max_output_size=MAX_ARTIFACT)
            except zstandard.ZstdError as err:
                raise RadrvError(f"{rec.path}: attachment {att.name} is damaged ({err})") from err
            out[role].write_bytes(data)
    return out
