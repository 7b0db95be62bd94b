"""One TOML configuration for every service: defaults shipped in the package, a user file overrides them.

Each section is a ``msgspec.Struct`` so a wrong key or type is reported with its place
(``estimator.alpha: Expected float``) before any service starts. The documented defaults live in
``radrv/data/config/default.toml``; keep the two in step (a test checks they agree).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import msgspec

from radrv.errors import RadrvError
from radrv.runtime.messages import HEARTBEAT_S, SpeedMode
from radrv.tomlfile import read_toml


class ZenohSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    connect: list[str] = []
    listen: list[str] = []
    router_listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    # A service refuses a message stamped further ahead of its own clock than this (s), or further
    # behind: no single message moves a clock, and nothing that old is about now.
    max_ahead_s: float = 0.5
    max_behind_s: float = 10.0

    def __post_init__(self) -> None:
        if not (self.max_ahead_s > 0 and self.max_behind_s > 0):
            raise ValueError("max_ahead_s and max_behind_s must be positive")


class ObserverSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """Signal processing and thresholds that turn force samples and chat into model-level events."""

    force_cutoff_hz: float = 5.0  # first-order low-pass on the force magnitude
    baseline_tau_s: float = 5.0  # time constant of the baseline (garment drag) tracker
    suspicion_n: float = 3.0  # excess force that makes a snag suspected (s0 -> s1) ...
    suspicion_dwell_s: float = 0.2  # ... when held this long
    mitigation_n: float = 9.0  # excess force that confirms a snag (s1 -> s4) ...
    mitigation_dwell_s: float = 0.2  # ... when held this long
    hard_limit_n: float = 25.0  # excess force that is an escalation at once
    clear_n: float = 2.0  # excess force under which a snag counts as freed ...
    clear_dwell_s: float = 0.3  # ... when held this long
    intent_confidence: float = 0.6  # NLU parse results below this confidence are ignored

    def __post_init__(self) -> None:
        if not 0 < self.clear_n < self.suspicion_n < self.mitigation_n < self.hard_limit_n:
            raise ValueError("need 0 < clear_n < suspicion_n < mitigation_n < hard_limit_n")
        if min(self.force_cutoff_hz, self.baseline_tau_s) <= 0:
            raise ValueError("force_cutoff_hz and baseline_tau_s must be positive")
        if min(self.suspicion_dwell_s, self.mitigation_dwell_s, self.clear_dwell_s) < 0:
            raise ValueError("dwell times must not be negative")
        if not 0 <= self.intent_confidence <= 1:
            raise ValueError("intent_confidence must be in [0, 1]")


class EstimatorSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """Priors and ageing of the Bayesian update (the paper's Section on runtime verification)."""

    c0: float = 10.0  # weight of the prior, in observations
    # per learnt state (by label, "s1"), a weight of its own: how sure the prior is there
    state_c0: dict[str, float] = msgspec.field(default_factory=lambda: {"s0": 3.0, "s1": 100.0})
    alpha: float = 1.4  # ageing factor >= 1: an observation weighs alpha^-(t_k - t_l)
    time_unit: Literal["observations", "seconds"] = "observations"  # unit of t_k - t_l
    priors: dict[str, float] = msgspec.field(default_factory=lambda: {
        "P2": 0.05, "P3": 0.3, "P4": 0.68, "P5": 0.5, "P6": 0.49, "P7": 0.6, "P8": 0.3, "P9": 0.945,
        "p10": 0.3})
    # per speed mode, priors that differ from ``priors`` (only the dressing states' parameters: the
    # others are learnt at every speed alike), e.g. {compliant = {P2 = 0.03, P9 = 0.96}}
    mode_priors: dict[SpeedMode, dict[str, float]] = {}
    # where each person's beliefs are kept across sessions (``--user ID``: <users_dir>/<ID>.json);
    # "": $XDG_DATA_HOME/radrv/users, else ~/.local/share/radrv/users
    users_dir: str = ""

    def __post_init__(self) -> None:
        if self.c0 <= 0 or any(not c > 0 for c in self.state_c0.values()):
            raise ValueError("c0 and state_c0's weights must be positive")
        if self.alpha < 1:
            raise ValueError("alpha must be >= 1")
        if any(not 0 <= p <= 1 for p in [*self.priors.values(),
                                         *(p for m in self.mode_priors.values() for p in m.values())]):
            raise ValueError("priors must be probabilities (each branch's sum is checked against the model)")


# The model instance's structural constants: [model] field -> the PRISM constant it sets. World,
# controller, observer and verifier all read them from [model]; nowhere else may give them a value.
STRUCTURAL = {"trajectory_steps": "MAX_TIME_TRAJECTORY", "retry_budget": "MAX_TIME"}


class ModelSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """The model instance every part of the loop shares (docs/runtime.md, "One model instance")."""

    trajectory_steps: int = 4  # trajectory segments per dressing attempt (MAX_TIME_TRAJECTORY)
    retry_budget: int = 3  # failed autonomous attempts per snag before abort (MAX_TIME)
    observation: str = ""  # how the observer sees the model; "": the shipped rad_snag.observe.toml

    def __post_init__(self) -> None:
        if self.trajectory_steps < 1 or self.retry_budget < 1:
            raise ValueError("trajectory_steps and retry_budget must be at least 1")

    def constants(self) -> dict[str, int]:
        """The structural constants by their PRISM names."""
        return {const: getattr(self, field) for field, const in STRUCTURAL.items()}


class VerifierSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    artifact: str = ""
    model: str = ""
    properties: str = ""
    cache_dir: str = ""
    confidence_samples: int = 2000
    seed: int = 0
    what_if_properties: str = ""
    defer_confidence: bool = True
    min_abort: float = 0.01
    parameters: list[str] = []
    region: str = ""  # where compile proves the chain well defined; "": rad_snag.toml's, "none": nowhere
    constants: dict[str, int | float] = msgspec.field(default_factory=lambda: {
        "C_S2": 10, "C_S8": 5, "R_S7": 10, "BASE_REWARD_S3": 20})
    fixed: dict[str, float] = {}

    def __post_init__(self) -> None:
        if self.confidence_samples < 0:
            raise ValueError("confidence_samples must not be negative")
        if not 0 <= self.min_abort < 1:
            raise ValueError("min_abort must be in [0, 1)")


class AdapterSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """The adaptation policy: which verdicts guard the task, hysteresis, and the command set points."""

    # fixed: always nominal, compliant: always compliant (both always autonomous); none: no commands
    policy: Literal["adaptive", "fixed", "compliant", "none"] = "adaptive"
    # properties whose bound must hold at a speed mode for the robot to dress at it; [] = every bounded one
    guard: list[str] = msgspec.field(default_factory=lambda: ["H1", "H3"])
    # a mode's guards hold when each holds with posterior probability >= 1 - delta; a mitigation is
    # viable when its success reaches min_mitigation_success with that probability
    delta: float = 0.2
    min_dwell_s: float = 5.0  # least time in compliant mode before going back to nominal
    # property -> margin below -value that aborts at the next snag (H3: expected escalation cost > C_S8)
    abort_margins: dict[str, float] = msgspec.field(default_factory=lambda: {"H3": 4.7})
    nominal_speed: float = 1.0  # speed scale of "continue"
    nominal_force_n: float = 30.0  # force limit of "continue" (excess newtons)
    compliant_speed: float = 0.5  # speed scale of "compliant"
    compliant_force_n: float = 20.0  # force limit of "compliant"
    valid_for_s: float = 1.0  # a command's lifetime: the controller falls back to compliant after it
    reissue_s: float = 0.4  # re-send the command in force this often (well before it expires)
    choice_margin: float = 0.02  # switch between HRI and autonomous only for at least this advantage
    min_mitigation_success: float = 0.2  # abort when neither mitigation promises this much success
    hri_retries: int = 1  # ask the user again at most this often per snag, then recover autonomously
    default_mitigation: Literal["hri", "autonomous"] = "autonomous"  # when no what-if value is known
    discomfort_hold_s: float = 10.0  # stay compliant this long after the user reports discomfort
    dependency_stop_s: float = 5.0  # observer, estimator or verifier lost this long: a controlled stop
    # one of them without a heartbeat (or that far behind its inputs) this long is lost too, though
    # its process lives (a stuck worker keeps its liveliness token)
    stale_after_s: float = 1.0

    def __post_init__(self) -> None:
        if min(self.min_dwell_s, self.hri_retries) < 0:
            raise ValueError("min_dwell_s and hri_retries must not be negative")
        if not 0 < self.delta < 1:
            raise ValueError("delta must be in (0, 1)")
        if self.stale_after_s < 2.5 * HEARTBEAT_S:
            raise ValueError(f"stale_after_s must be at least {2.5 * HEARTBEAT_S:g} s: heartbeats come every "
                             f"{HEARTBEAT_S:g} s")
        if not 0 < self.reissue_s < self.valid_for_s:
            raise ValueError("need 0 < reissue_s < valid_for_s (re-issue before expiry)")
        if not (0 < self.compliant_speed <= self.nominal_speed and self.compliant_force_n > 0):
            raise ValueError("need 0 < compliant_speed <= nominal_speed and a positive force limit")


class SimulationSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """The simulated low-level controller and dressing world (the stand-in for a robot bridge)."""

    scenario: str = "nominal"  # a shipped scenario name (nominal, snag_prone, ...) or a TOML file path
    seed: int = 0  # seed of the world's random generator: same seed, same session
    force_rate_hz: float = 100.0  # force/torque sample rate
    progress_rate_hz: float = 10.0  # trajectory progress messages per second
    baseline_n: float = 8.0  # garment drag force while dressing without a snag
    noise_n: float = 0.4  # standard deviation of the sensor noise
    noise_tau_s: float = 0.03  # correlation time of the noise (first-order filtered Gaussian)
    band_n: float = 6.0  # excess force of a snag that has caught but not tightened (monitoring)
    confirm_n: float = 13.0  # excess force of a tightened snag (the robot stops and mitigates)
    escalation_n: float = 40.0  # peak excess force of an escalating snag
    ramp_s: float = 0.3  # time for a snag to build up to a force level
    spike_s: float = 0.05  # time for an escalation to reach its peak
    release_s: float = 0.2  # time for the force to fall back once the garment is free
    nominal_force_limit_n: float = 30.0  # reactive stop above this excess force (until commanded)
    compliant_speed: float = 0.5  # speed scale when the command stream is stale or missing
    compliant_force_limit_n: float = 20.0  # force limit when the command stream is stale or missing
    # the controller's own envelope: a command asking for more is clamped (force: nominal_force_limit_n)
    max_speed_scale: float = 1.0
    max_command_valid_s: float = 3.0
    decision_timeout_s: float = 1.0  # wait this long for a mitigation command, then use the default
    default_mitigation: Literal["hri", "autonomous"] = "autonomous"  # the low level's own choice
    hri_timeout_s: float = 6.0  # no answer from the user within this: the request failed
    user_delay_min_s: float = 1.0  # the user answers after a delay uniform in [min, max]
    user_delay_max_s: float = 3.0
    attempt_s: float = 1.5  # duration of one autonomous recovery attempt
    max_mitigation_s: float = 60.0  # a snag not freed within this aborts the task
    pain_slowdown: float = 0.6  # each report of discomfort or pain multiplies the speed by this
    pain_abort_reports: int = 3  # this many reports of pain or discomfort in one episode abort it
    pain_repeat_s: float = 0.5  # an escalation's pain report is followed by "stop" after this
    abort_backoff_s: float = 1.0  # backing off after an abort, before moving home
    complete_s: float = 0.5  # from trajectory complete to home
    home_step_s: float = 1.0  # one model step at home: stay (p10) or start a new attempt
    rasa_fraction: float = 0.5  # share of utterances delivered as Rasa-style NLU parse results

    def __post_init__(self) -> None:
        if self.force_rate_hz <= 0 or self.progress_rate_hz <= 0:
            raise ValueError("rates must be positive")
        if not 0 < self.band_n < self.confirm_n < self.escalation_n:
            raise ValueError("need 0 < band_n < confirm_n < escalation_n")
        if not self.confirm_n < self.compliant_force_limit_n <= self.nominal_force_limit_n:
            raise ValueError("need confirm_n < compliant_force_limit_n <= nominal_force_limit_n")
        if not 0 < self.compliant_speed <= 1 or not 0 < self.pain_slowdown <= 1:
            raise ValueError("compliant_speed and pain_slowdown must be in (0, 1]")
        if not (self.compliant_speed <= self.max_speed_scale <= 1.5 and self.max_command_valid_s > 0):
            raise ValueError("need compliant_speed <= max_speed_scale <= 1.5 and a positive "
                             "max_command_valid_s")
        if not 0 <= self.user_delay_min_s <= self.user_delay_max_s < self.hri_timeout_s:
            raise ValueError("need 0 <= user_delay_min_s <= user_delay_max_s < hri_timeout_s")
        if self.pain_abort_reports < 1:
            raise ValueError("pain_abort_reports must be at least 1")
        if not 0 <= self.rasa_fraction <= 1:
            raise ValueError("rasa_fraction must be in [0, 1]")


class RosSection(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    """How the bridge (and the simulated robot of ``radrv up --ros``) speak ROS 2 on Zenoh."""

    flavour: Literal["rmw_zenoh", "ros2dds"] = "rmw_zenoh"
    domain: int = 0  # ROS_DOMAIN_ID (rmw_zenoh's keys and tokens begin with it)
    distro: Literal["humble", "jazzy", "kilted", "rolling"] = "jazzy"
    namespace: str = "/"
    topic_map: str = ""  # "" for the shipped one
    node: str = "radrv_bridge"
    rasa_url: str = ""  # a Rasa server parsing plain-text utterances ("" for none)
    rasa_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0 <= self.domain <= 232:
            raise ValueError("domain must be a ROS domain id, 0..232")
        if self.rasa_url and not self.rasa_url.startswith(("http://", "https://")):
            raise ValueError("rasa_url must be an http:// or https:// URL")
        if not self.rasa_timeout_s > 0:
            raise ValueError("rasa_timeout_s must be positive")


class Config(msgspec.Struct, kw_only=True, forbid_unknown_fields=True, frozen=True):
    zenoh: ZenohSection = msgspec.field(default_factory=ZenohSection)
    model: ModelSection = msgspec.field(default_factory=ModelSection)
    observer: ObserverSection = msgspec.field(default_factory=ObserverSection)
    estimator: EstimatorSection = msgspec.field(default_factory=EstimatorSection)
    verifier: VerifierSection = msgspec.field(default_factory=VerifierSection)
    adapter: AdapterSection = msgspec.field(default_factory=AdapterSection)
    simulation: SimulationSection = msgspec.field(default_factory=SimulationSection)
    ros: RosSection = msgspec.field(default_factory=RosSection)

    def __post_init__(self) -> None:
        adapter, sim = self.adapter, self.simulation
        envelope = (("nominal_speed", "max_speed_scale"), ("nominal_force_n", "nominal_force_limit_n"),
                    ("valid_for_s", "max_command_valid_s"))
        for name, limit_name in envelope:
            asked, limit = getattr(adapter, name), getattr(sim, limit_name)
            if asked > limit:
                raise ValueError(f"adapter.{name} = {asked:g} is outside the controller's envelope "
                                 f"(simulation.{limit_name} = {limit:g}): every command would be clamped")
        for field, const in STRUCTURAL.items():
            given, value = self.verifier.constants.get(const), getattr(self.model, field)
            if given is not None and given != value:
                raise ValueError(f"verifier.constants.{const} = {given} disagrees with model.{field} = "
                                 f"{value}; set model.{field} only (world, controller and verifier "
                                 "all follow it)")

    def compile_constants(self) -> dict[str, int | float]:
        """The verifier's constants: [verifier] constants with the model instance's structure."""
        return {**self.verifier.constants, **self.model.constants()}


# Tables whose keys are a choice, not values of fixed keys: a user's table replaces the default whole
# (``abort_margins = {}`` means no aborts, not "the defaults and nothing more").
WHOLE = {("adapter", "abort_margins"), ("estimator", "state_c0")}


def merge_tables(base: dict[str, Any], over: dict[str, Any], where: tuple[str, ...] = ()) -> dict[str, Any]:
    """``over`` on top of ``base``, table by table: a user file overrides single values, not sections."""
    out = dict(base)
    for k, v in over.items():
        path = (*where, k)
        nested = isinstance(v, dict) and isinstance(out.get(k), dict) and path not in WHOLE
        out[k] = merge_tables(out[k], v, path) if nested else v
    return out


def default_toml() -> str:
    return resources.files("radrv").joinpath("data/config/default.toml").read_text()


# Keys an earlier radrv read, and where the value lives now (a user file naming one is refused).
MOVED = {("simulation", "max_attempts"): "now model.retry_budget (one value for the world, the controller "
                                         "and the verifier)",
         ("adapter", "enter_margin"): "gone: a guard holds by its posterior probability (adapter.delta)",
         ("adapter", "leave_margin"): "gone: a guard holds by its posterior probability (adapter.delta)"}


PRESETS = ("paper-guard",)  # shipped configuration files, by name (radrv/data/config/<name>.toml)


def load_config(path: str | Path | None = None, *more: str | Path) -> Config:
    """The shipped defaults, overridden by ``path`` (a file, or a shipped preset's name) when given,
    and by each of ``more`` in turn (``load_config("mine.toml", "paper-guard")``: the preset on top)."""
    data = tomllib.loads(default_toml())
    where = "default.toml"
    for given in (path, *more):
        if given is None:
            continue
        if str(given) in PRESETS:
            given = Path(str(resources.files("radrv").joinpath(f"data/config/{given}.toml")))
        where = str(given)
        user = read_toml(given, "configuration")
        for (section, key), now in MOVED.items():
            if key in user.get(section, {}):
                raise RadrvError(f"{given}: {section}.{key} is {now}")
        data = merge_tables(data, user)
    try:
        return msgspec.convert(data, Config)
    except msgspec.ValidationError as err:
        raise RadrvError(f"{where}: {err}") from err
