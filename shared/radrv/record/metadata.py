"""The metadata records of a recording: enough, with the messages, to explain and re-run a session.

``session`` says who recorded what; ``config`` holds the whole configuration in force as JSON (so
``replay --check`` rebuilds the very same logic); ``model`` and ``artifact`` pin the verified model
and the compiled artifact by hash.
"""

from __future__ import annotations

import hashlib
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec

from radrv.errors import RadrvError
from radrv.runtime.artifact_source import shipped
from radrv.runtime.config import STRUCTURAL, Config, load_config

Records = dict[str, dict[str, str]]


def file_digest(path: str | Path) -> str:
    """``sha256:<hex>`` of a file's bytes, or "" when there is no such file (or no path)."""
    if not path:
        return ""
    try:
        return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def session_metadata(config: Config, config_source: str | None, robot: str | None,
                     key_exprs: Sequence[str]) -> Records:
    from importlib.metadata import version

    records: Records = {
        "session": {
            "robot": robot or "*",
            "keys": " ".join(key_exprs),
            "recorder": f"radrv {version('radrv')}",
            "host": socket.gethostname(),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
        "config": {"source": config_source or "defaults", "json": msgspec.json.encode(config).decode()},
    }
    records.update(model_metadata(config))
    return records


def model_metadata(config: Config) -> Records:
    """The model and artifact the verifier runs with, as it identifies them (a recording must explain
    itself: the model hash is the one stored in artifacts, the compile key names the cached artifact)."""
    from radrv.param.compile import model_hash
    from radrv.prism.parser import load_model
    from radrv.runtime.artifact_source import properties_by_role, settings_from

    section = config.verifier
    props = properties_by_role(section)["requirements"]
    try:
        settings = settings_from(config, props)
        model = load_model(str(settings.model))
        digest = model_hash(model.source, settings.constants)
        key = settings.key()
    except (RadrvError, OSError) as err:  # the recorder records even when the model is broken
        return {"model": {"error": str(err)}}
    return {
        "model": {"path": str(settings.model), "hash": digest, "file": file_digest(settings.model)},
        "artifact": {"path": section.artifact, "file": file_digest(section.artifact),
                     "properties": props, "compile_key": key},
    }


def recorded_config(records: Records, where: str) -> Config:
    """The configuration a recording was made with (the defaults when it holds none)."""
    text = records.get("config", {}).get("json")
    if text is None:
        return load_config(None)
    try:
        return msgspec.convert(migrate(msgspec.json.decode(text)), Config)
    except (msgspec.DecodeError, msgspec.ValidationError) as err:
        raise RadrvError(f"{where}: metadata 'config' is not a configuration of this radrv: {err}") from err


def migrate(data: dict[str, Any]) -> dict[str, Any]:
    """A configuration recorded before the [model] section, as this radrv spells it: the structural
    constants the verifier compiled with become [model], the controller's ``max_attempts`` goes
    (it was the same budget), and an empty model path still names the model checked then."""
    if "model" in data:
        return data
    verifier = dict(data.get("verifier", {}))
    constants = dict(verifier.get("constants", {}))
    simulation = dict(data.get("simulation", {}))
    attempts = simulation.pop("max_attempts", 3)
    model = {field: constants.pop(const) for field, const in STRUCTURAL.items() if const in constants}
    model.setdefault("retry_budget", attempts)
    if not verifier.get("model"):
        verifier["model"] = str(shipped("rad_snag.pm"))
    for key, name in (("properties", "rad_snag.pctl"), ("what_if_properties", "rad_snag_whatif.pctl")):
        if not verifier.get(key):
            verifier[key] = str(shipped(name))
    return {**data, "model": model, "verifier": {**verifier, "constants": constants},
            "simulation": simulation}


def with_overrides(config: Config, overrides: dict[str, Any], where: str) -> Config:
    """``config`` with some values replaced, by the loader's own rule (tables merge, values replace)."""
    from radrv.runtime.config import merge_tables

    try:
        return msgspec.convert(merge_tables(msgspec.to_builtins(config), overrides), Config)
    except msgspec.ValidationError as err:
        raise RadrvError(f"{where}: {err}") from err


def override_file(config: Config, path: str | Path) -> Config:
    """``config`` with the values of a TOML file on top (``replay --check --config FILE``)."""
    from radrv.tomlfile import read_toml

    data = read_toml(path, "configuration")
    return with_overrides(config, data, str(path))
