"""The shipped defaults of every section: the TOML file and the Structs agree, every value in the file
is documented, and a user file overrides them as documented."""

from __future__ import annotations

import re
import tomllib

import msgspec
import pytest
from radrv.runtime.config import (
    AdapterSection,
    EstimatorSection,
    ModelSection,
    ObserverSection,
    RosSection,
    SimulationSection,
    VerifierSection,
    default_toml,
    load_config,
)

SECTIONS = {"model": ModelSection, "observer": ObserverSection, "estimator": EstimatorSection,
            "verifier": VerifierSection, "adapter": AdapterSection, "simulation": SimulationSection,
            "ros": RosSection}


@pytest.mark.parametrize("name", sorted(SECTIONS))
def test_toml_defaults_equal_struct_defaults(name: str) -> None:
    in_file = tomllib.loads(default_toml())[name]
    struct = SECTIONS[name]
    assert set(in_file) == set(struct.__struct_fields__)
    assert msgspec.convert(in_file, struct) == struct()


@pytest.mark.parametrize("name", sorted(SECTIONS))
def test_every_value_is_commented(name: str) -> None:
    lines = default_toml().splitlines()
    start = lines.index(f"[{name}]")
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    key = re.compile(r"^[A-Za-z_0-9]+ = ")
    for i in range(start + 1, end):
        if key.match(lines[i]) and "#" not in lines[i]:
            # Documented by the comment right above it, or above the group of settings it belongs to.
            j = i - 1
            while key.match(lines[j]):
                j -= 1
            assert lines[j].startswith("#"), lines[i]


def test_a_user_file_overrides_values_and_replaces_the_abort_margins_whole(tmp_path) -> None:
    path = tmp_path / "radrv.toml"
    path.write_text("[estimator]\npriors = { P2 = 0.05, P9 = 0.9 }\n\n[adapter]\nabort_margins = {}\n")
    cfg = load_config(path)
    assert cfg.estimator.priors == {**EstimatorSection().priors, "P2": 0.05, "P9": 0.9}  # merged
    assert cfg.adapter.abort_margins == {}  # no aborts, as written
    path.write_text("[adapter]\nabort_margins = { H1 = 0.3 }\n")
    assert load_config(path).adapter.abort_margins == {"H1": 0.3}
