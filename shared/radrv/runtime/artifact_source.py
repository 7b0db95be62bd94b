"""Where the verifier's closed forms come from: a given artifact, the cache, or a fresh compile.

The verifier, the recorder (which attaches the artifacts) and a recording's metadata all find them
here, by the [verifier] and [model] configuration sections.

Compiling the paper's model takes seconds, evaluating it microseconds, so the artifact is compiled
once and cached under a key that covers everything it depends on (model text, properties text,
parameters, constants). A given artifact is trusted only if its model hash matches the configured
model: a stale artifact silently verifying an old model would be worse than a slow start.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from importlib import resources
from pathlib import Path
from typing import Any

from radrv.errors import RadrvError
from radrv.runtime.config import Config, VerifierSection

ARTIFACT_SUFFIX = ".artifact.json"


@dataclass(frozen=True)
class CompileSettings:
    model: Path
    properties: Path
    parameters: tuple[str, ...]
    constants: dict[str, int | Fraction]
    region: dict[str, tuple[Fraction, Fraction] | None]  # per parameter, its checked range (or None)

    def key(self) -> str:
        """Hash of every input of the compile: a change in any of them means a new artifact."""
        h = hashlib.sha256()
        region = {p: None if r is None else [str(r[0]), str(r[1])] for p, r in self.region.items()}
        for part in (self.model.read_bytes(), self.properties.read_bytes(),
                     json.dumps(list(self.parameters)).encode(), json.dumps(region).encode(),
                     json.dumps({k: str(v) for k, v in sorted(self.constants.items())}).encode()):
            h.update(len(part).to_bytes(8, "big"))
            h.update(part)
        return h.hexdigest()


def shipped(name: str) -> Path:
    return Path(str(resources.files("radrv").joinpath(f"data/models/{name}")))


def _constant(value: int | float) -> int | Fraction:
    return value if isinstance(value, int) else Fraction(str(value))


MODEL = "rad_snag_runtime.pm"  # the verifier's default model, its requirements and what-if properties
REQUIREMENTS = "rad_snag_runtime.pctl"
WHAT_IF = "rad_snag_runtime_whatif.pctl"


def settings_from(cfg: Config, properties: str) -> CompileSettings:
    """Compile inputs from the [verifier] and [model] sections, for one properties file."""
    section = cfg.verifier
    model = Path(section.model) if section.model else shipped(MODEL)
    for what, path in (("model", model), ("properties", Path(properties))):
        if not path.is_file():
            raise RadrvError(f"[verifier] {what}: no such file {path}")
    constants = {k: _constant(v) for k, v in cfg.compile_constants().items()}
    params = tuple(section.parameters) or open_parameters(model, list(constants))
    return CompileSettings(model, Path(properties), params, constants, checked_region(section.region, params))


def checked_region(text: str, params: Sequence[str]) -> dict[str, tuple[Fraction, Fraction] | None]:
    """Each parameter's checked range: from ``text`` (PRISM's -param spelling), the shipped
    rad_snag.toml's when empty, none at all for "none"."""
    from radrv.param.settings import shipped_settings
    from radrv.prism import parse_param_ranges

    if text == "none":
        return dict.fromkeys(params)
    try:
        ranges = parse_param_ranges(text) if text else shipped_settings().region
    except RadrvError as err:
        raise RadrvError(f"[verifier] region: {err.message}") from err
    return {p: ranges.get(p) for p in params}


def open_parameters(model_path: Path, fixed: Sequence[str]) -> tuple[str, ...]:
    """The model's undefined constants that ``fixed`` gives no value: the parameters left open."""
    from radrv.prism import load_model

    return tuple(c.name for c in load_model(str(model_path)).constants
                 if c.value is None and c.name not in fixed)


def cache_dir(section: VerifierSection) -> Path:
    if section.cache_dir:
        return Path(section.cache_dir)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "radrv"


def obtain(settings: CompileSettings, cache: Path, log: Callable[..., None],
           given: str = "") -> tuple[Any, dict[str, Any]]:
    """(artifact, description): ``given`` if it matches the model, else the cache, else compiled."""
    from radrv import load_artifact
    from radrv.param.compile import compile_properties, model_hash
    from radrv.prism.parser import load_model

    expected = model_hash(load_model(str(settings.model)).source, settings.constants)
    if given:
        artifact = load_artifact(given)
        if artifact.data.model_hash == expected:
            return artifact, {"source": "artifact", "path": given, "model_hash": expected}
        log("warning", "artifact_stale", path=given, artifact_hash=artifact.data.model_hash,
            model_hash=expected, action="recompiling the configured model")
    path = cache / f"{settings.key()}{ARTIFACT_SUFFIX}"
    if path.is_file():
        try:
            return load_artifact(path), {"source": "cache", "path": str(path), "model_hash": expected}
        except RadrvError as err:
            log("warning", "cache_unreadable", path=str(path), error=str(err))
    log("info", "compiling", model=str(settings.model), properties=str(settings.properties),
        parameters=list(settings.parameters))
    artifact = compile_properties(settings.model, settings.properties, settings.region, settings.constants)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        artifact.save(tmp)
        tmp.replace(path)  # atomic: a concurrent verifier never reads half a file
    except OSError as err:  # a read-only cache costs start-up time, not the service
        log("warning", "cache_unwritable", path=str(path), error=err.strerror)
        return artifact, {"source": "compiled", "path": "", "model_hash": expected}
    return artifact, {"source": "compiled", "path": str(path), "model_hash": expected}


def properties_by_role(section: VerifierSection) -> dict[str, str]:
    """The properties file of each artifact the verifier uses: the requirements, and the what-if
    choices unless disabled (``what_if_properties = "none"``)."""
    roles = {"requirements": section.properties or str(shipped(REQUIREMENTS))}
    if section.what_if_properties != "none":
        roles["what_if"] = section.what_if_properties or str(shipped(WHAT_IF))
    return roles


def cached_path(cfg: Config, properties: str) -> Path:
    """Where the cache keeps the artifact of ``properties`` under this configuration."""
    return cache_dir(cfg.verifier) / f"{settings_from(cfg, properties).key()}{ARTIFACT_SUFFIX}"


def verifier_artifacts(cfg: Config,
                       log: Callable[..., None]) -> tuple[Any, Any | None, dict[str, Any]]:
    """The requirements artifact, the what-if artifact (None when disabled) and where they came from."""
    section = cfg.verifier
    cache = cache_dir(section)
    found, info = {}, {}
    for role, props in properties_by_role(section).items():
        given = section.artifact if role == "requirements" else ""
        found[role], info[role] = obtain(settings_from(cfg, props), cache, log, given)
    return found["requirements"], found.get("what_if"), info
