"""Scenario files: the hidden ground truth of a simulated dressing world, and what it means for the model.

A scenario gives per-segment probabilities at nominal speed and their drift over the session. The
truth maps onto the pDTMC's parameters (``model_params``), so a test can check that the estimator,
fed only by what the observer sees, converges to them.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import msgspec
from radrv.errors import RadrvError

SHIPPED = ("nominal", "snag_prone", "drifting", "unhelpful_user", "stuck_garment")


class Truth(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Hidden probabilities, per segment at nominal speed (speed scale 1)."""

    snag: float  # a snag starts in a segment without one: 1 - P9
    detectable: float  # the new snag builds up visibly in the force (P2 = snag * detectable) ...
    # ... otherwise it escalates at once, unnoticed (s0 -> s2)
    monitor_stay: float  # a caught snag stays mild for one more segment: P3
    confirm: float  # a caught snag tightens and the robot stops: P4 (the rest escalates)
    hri_success: float  # the user frees the garment when asked: 1 - P8
    no_answer: float  # share of the user's failures that are silence rather than "I can't"
    autonomous_success: float  # one autonomous recovery attempt frees it: P7
    stay_home: float  # per home step, no new dressing attempt yet: p10
    pain_escalation: float = 0.5  # share of escalations the user reports (pain); the rest hit the force
    discomfort: float = 0.0  # the user reports mild discomfort during a segment

    def __post_init__(self) -> None:
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"{name} = {value} is not a probability")
        if self.monitor_stay + self.confirm > 1:
            raise ValueError("monitor_stay + confirm must not exceed 1")


class Drift(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """From episode ``at_episode`` on, the given truth values replace the earlier ones."""

    at_episode: int
    truth: dict[str, float]


class Scenario(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    name: str
    description: str
    truth: Truth
    # trajectory segments per attempt: [model] trajectory_steps; a scenario that states it must agree
    segments: int | None = None
    segment_s: float = 2.0  # duration of a segment at nominal speed
    episodes: int = 6  # dressing attempts in one evaluation session
    speed_exponent: float = 2.0  # the snag rate scales with speed ** speed_exponent
    drift: list[Drift] = []

    def __post_init__(self) -> None:
        if (self.segments or 1) < 1 or self.segment_s <= 0 or self.episodes < 1 or self.speed_exponent < 0:
            raise ValueError("segments, segment_s and episodes must be positive, speed_exponent >= 0")
        for d in self.drift:
            self.truth_at(d.at_episode)  # validates the overrides

    def truth_at(self, episode: int) -> Truth:
        """The truth in force during ``episode`` (drifts applied in file order)."""
        values = msgspec.structs.asdict(self.truth)
        for d in self.drift:
            if episode >= d.at_episode:
                unknown = sorted(set(d.truth) - set(values))
                if unknown:
                    raise ValueError(f"drift at episode {d.at_episode}: unknown truth field {unknown[0]!r}")
                values.update(d.truth)
        return msgspec.convert(values, Truth)


def snag_rate(truth: Truth, speed: float, exponent: float) -> float:
    return min(1.0, truth.snag * speed**exponent)


def model_params(truth: Truth, speed: float = 1.0, exponent: float = 2.0) -> dict[str, float]:
    """The pDTMC parameters this truth induces at ``speed`` (P5/P6 are the policy's, not the world's)."""
    snag = snag_rate(truth, speed, exponent)
    return {
        "P9": 1.0 - snag,
        "P2": snag * truth.detectable,
        "P3": truth.monitor_stay,
        "P4": truth.confirm,
        "P7": truth.autonomous_success,
        "P8": 1.0 - truth.hri_success,
        "p10": truth.stay_home,
    }


def load_scenario(name_or_path: str) -> Scenario:
    """A shipped scenario by name (``snag_prone`` or, as a CLI user types it, ``snag-prone``), or a
    scenario TOML file; errors name the file and the field."""
    if name_or_path.replace("-", "_") in SHIPPED:
        name_or_path = name_or_path.replace("-", "_")
        where = f"scenarios/{name_or_path}.toml"
        text = resources.files("radrv").joinpath(f"data/{where}").read_text()
    else:
        where = name_or_path
        try:
            text = Path(name_or_path).read_text()
        except OSError as err:
            raise RadrvError(f"scenario {name_or_path!r}: not a shipped scenario ({', '.join(SHIPPED)}) "
                             f"and not a readable file ({err.strerror})") from err
    try:
        return msgspec.convert(tomllib.loads(text), Scenario)
    except tomllib.TOMLDecodeError as err:
        raise RadrvError(f"{where}: {err}") from err
    except msgspec.ValidationError as err:
        raise RadrvError(f"{where}: {err}") from err
