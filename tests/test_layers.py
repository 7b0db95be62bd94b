"""The layering holds: every import of every module, read from the source (imports inside functions
and ``importlib.import_module("...")`` included), goes to its own layer or a lower one.

    radrv.errors, radrv.tomlfile  <  radrv.prism, radrv.dtmc  <  radrv.check, radrv.param  <  radrv.runtime,
    radrv.record, radrv.ros2  <  the services (radrv.services.<name>)  <  their composition and its in-process
    drivers (radrv.services.pipeline, .sessions, .calibration)  <  radrv.cli

The services' logic (processors) opens no Zenoh session, reads no clock and starts no thread or
process; no service imports another (only the composition imports them all).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS: tuple[tuple[str, ...], ...] = (
    ("radrv.errors", "radrv.tomlfile"),
    ("radrv.prism", "radrv.dtmc"),
    ("radrv.check", "radrv.param"),
    ("radrv.runtime", "radrv.record", "radrv.ros2"),
    ("radrv.services",),
    ("radrv.services.pipeline", "radrv.services.sessions", "radrv.services.calibration"),
    ("radrv.cli",),
)
# Off the processors' path: the recorder and the live Foxglove view are services but no processors
# (raw payloads to a file, to a WebSocket server), and the verifier's confidence process is a backend
# the live wiring forks and attaches.
NOT_PROCESSORS = ("radrv.services.recorder.service", "radrv.services.foxglove.service",
                  "radrv.services.verifier.offload")
PROCESSOR_FORBIDDEN = ("zenoh", "radrv.runtime.service", "radrv.runtime.router", "radrv.runtime.supervise",
                       "time", "threading", "multiprocessing", "subprocess", "socket")


def module_name(path: Path) -> str:
    """The import name of a source file (``services/`` is installed as ``radrv.services``)."""
    rel = path.relative_to(ROOT)
    parts = list(rel.with_suffix("").parts)
    parts = ["radrv", *parts[2:]] if parts[:2] == ["shared", "radrv"] else ["radrv", *parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def sources() -> list[Path]:
    return sorted([*(ROOT / "shared" / "radrv").rglob("*.py"), *(ROOT / "services").rglob("*.py")])


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, wherever in the file."""
    tree = ast.parse(path.read_text(), str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert not node.level, f"{path}:{node.lineno}: relative import (the project writes them absolute)"
            base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) \
                == "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            found.add(str(node.args[0].value))
    return found


def layer(module: str) -> int | None:
    """The layer of the longest prefix that names ``module``'s package."""
    best: tuple[int, int] | None = None  # (prefix length, rank)
    for rank, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[0]):
                best = (len(p), rank)
    return None if best is None else best[1]


def test_the_walk_sees_what_it_must() -> None:
    """The walker finds lazy, relative and importlib imports (else the tests below prove nothing)."""
    names = {module_name(p) for p in sources()}
    assert {"radrv.services.verifier.logic", "radrv.record.check", "radrv.services.pipeline"} <= names
    assert "radrv.services.verifier.logic" in imports(ROOT / "services" / "pipeline.py")  # lazy
    cli = imports(ROOT / "shared" / "radrv" / "cli" / "__init__.py")
    assert "radrv.errors" in cli


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_a_higher_layer(path: Path) -> None:
    own = layer(module_name(path))
    if own is None:  # the package root: ``radrv`` re-exports load_artifact lazily
        return
    higher = sorted(m for m in imports(path) if (rank := layer(m)) is not None and rank > own)
    assert not higher, f"{module_name(path)} (layer {own}) imports {higher}"


def test_the_library_never_imports_the_services() -> None:
    """The issue's own words, said once more in the plainest form."""
    library = [p for p in sources() if layer(module_name(p)) in (0, 1, 2, 3)]
    assert len(library) > 40
    offenders = {module_name(p): sorted(m for m in imports(p) if m.startswith("radrv.services"))
                 for p in library}
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("path", [p for p in sources() if module_name(p).count(".") == 3
                                  and module_name(p).startswith("radrv.services.")
                                  and module_name(p) not in NOT_PROCESSORS],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_processors_open_no_session_read_no_clock_and_import_no_other_service(path: Path) -> None:
    name = module_name(path)
    service = ".".join(name.split(".")[:3])
    found = imports(path)
    forbidden = sorted(m for m in found if any(m == f or m.startswith(f + ".") for f in PROCESSOR_FORBIDDEN))
    assert not forbidden, f"{name} imports {forbidden}"
    others = sorted(m for m in found if m.startswith("radrv.services.") and not m.startswith(service))
    assert not others, f"{name} imports another service: {others}"
