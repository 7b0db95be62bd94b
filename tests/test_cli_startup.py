"""What a ``radrv`` process imports: a command loads what it uses, and nothing a parse does not need.

Start-up time is most of ``radrv compile`` on small models; these tests pin the imports that decide
it (they time nothing).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from radrv.cli import COMMANDS

MODELS = Path(__file__).resolve().parents[1] / "shared" / "radrv" / "data" / "models"
HEAVY = ("lark", "matplotlib", "zenoh", "numpy", "mcap", "stormpy")
# standard modules that cost milliseconds each and compile does without (pathlib pulls urllib.parse,
# shutil bz2 and lzma)
STDLIB = ("pathlib", "dataclasses", "json", "shutil")


def loaded_after(argv: list[str], watched: tuple[str, ...] = HEAVY) -> tuple[set[str], str]:
    """The ``watched`` modules ``radrv ARGV`` imports in a fresh process (not those the interpreter's
    start-up already had: an editable install's finder imports pathlib), and its output."""
    probe = ("import sys\nstart = set(sys.modules)\nfrom radrv.cli import main\n"
             "try:\n    main(sys.argv[1:])\n"
             f"finally:\n    new = [m for m in {watched!r} if m in sys.modules and m not in start]\n"
             "    print('loaded:', *sorted(new), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True, check=False)
    (line,) = [line for line in done.stderr.splitlines() if line.startswith("loaded:")]
    return set(line.split()[1:]), done.stdout


def test_compile_imports_no_parser_generator_plot_or_bus() -> None:
    argv = ["compile", str(MODELS / "rad_snag.pm"), str(MODELS / "rad_snag.pctl"),
            "--param", "P2,P4,P5,P7,P8", "--json", "--const",
            "P3=0.1,P6=0.05,P9=0.1,p10=0.8,C_S2=10,C_S8=5,R_S7=10,BASE_REWARD_S3=20,MAX_TIME_TRAJECTORY=2,MAX_TIME=2"]
    loaded, out = loaded_after(argv, HEAVY + STDLIB)
    assert json.loads(out)["parameters"] == ["P2", "P4", "P5", "P7", "P8"]
    assert loaded == set()


def test_the_help_lists_every_command_and_imports_none() -> None:
    heavy, out = loaded_after(["--help"])
    listed = {line.split()[0] for line in out.splitlines() if line.startswith("    ") and line[4] != " "}
    assert listed == set(COMMANDS), out
    assert heavy == set()


def test_a_command_s_help_is_its_own() -> None:
    _, out = loaded_after(["compile", "--help"])
    assert out.startswith("usage: radrv compile ") and "--param" in out


def test_help_wraps_to_the_columns_asked_for() -> None:
    done = subprocess.run([sys.executable, "-m", "radrv.cli", "--help"], capture_output=True, text=True,
                          check=True, env={**os.environ, "COLUMNS": "50"})
    lines = done.stdout.splitlines()
    assert max(map(len, lines)) <= 50 and len(lines) > 10


def test_evaluate_imports_neither_numpy_nor_the_bus() -> None:
    """A closed loop whose policy reads no confidences draws no Monte Carlo samples: nothing in it
    needs numpy, and a process of a few sessions was a third import."""
    loaded, out = loaded_after(["evaluate", "--policy", "fixed", "--sessions", "1", "--episodes", "1",
                                "--workers", "1", "--json"])
    assert json.loads(out)["sessions"] == 1
    assert loaded == set()
