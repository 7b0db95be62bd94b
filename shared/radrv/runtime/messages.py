"""The wire contract: every message radrv sends is one of these ``msgspec.Struct``s, encoded as JSON.

Each carries a schema version ``v``, the robot id and ``stamp_ns``: the time of the event it describes
(the sensor's stamp, propagated downstream), so ageing and replay never depend on a receiving clock.
"""

from __future__ import annotations

import hashlib
from typing import Annotated, Any, Literal

import msgspec

SCHEMA_VERSION = 1
ENCODING = "application/json"

# Range constraints checked on decode: an out-of-range field is rejected with its name and reason.
# (Constructing a Struct does not check them; producers are trusted, the wire is not.)
NonNegInt = Annotated[int, msgspec.Meta(ge=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Positive = Annotated[float, msgspec.Meta(gt=0)]
Probability = Annotated[float, msgspec.Meta(ge=0, le=1)]
StateIndex = NonNegInt  # an abstract state: the model instance says which exist (runtime/instance.py)
Stamp = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]  # nanoseconds; MCAP times are 64-bit
Version = Annotated[int, msgspec.Meta(ge=1, le=SCHEMA_VERSION)]  # an unknown version is refused
RobotId = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
Name = Annotated[str, msgspec.Meta(max_length=200)]  # identifiers: kinds, names, keys
Text = Annotated[str, msgspec.Meta(max_length=4000)]  # what people read: reasons, utterances
MAX_PAYLOAD = 64 * 1024  # bytes of one message on the wire (the largest radrv sends: ~3 KB)
# newtons or newton-metres: a force/torque sensor saturates far below; beyond, a sample is a fault
# (and 1e300 squared is no longer a number)
MAX_WRENCH = 1e6
WrenchComponent = Annotated[float, msgspec.Meta(ge=-MAX_WRENCH, le=MAX_WRENCH)]


def _shared(value: Any, memo: dict[int, Any]) -> Any:
    """``__deepcopy__`` of a frozen message or part of one: a value, so a deep copy of the state
    holding it (``replay --check`` tries histories on copies of processors) shares it."""
    return value


class Message(msgspec.Struct, kw_only=True, frozen=True):
    robot: RobotId
    stamp_ns: Stamp
    v: Version = SCHEMA_VERSION

    __deepcopy__ = _shared


class Vector3(msgspec.Struct, frozen=True):
    x: WrenchComponent
    y: WrenchComponent
    z: WrenchComponent

    __deepcopy__ = _shared


class Wrench(Message, kw_only=True, frozen=True):
    """A force/torque sample, like ``geometry_msgs/WrenchStamped`` (newtons, newton-metres)."""

    force: Vector3
    torque: Vector3
    frame_id: Name = ""


class TrajectoryProgress(Message, kw_only=True, frozen=True):
    """Progress of the dressing trajectory, from the low-level controller."""

    episode: NonNegInt  # dressing attempt number, from 0
    segment: NonNegInt  # current segment index, from 0
    segments: Annotated[int, msgspec.Meta(ge=1)]  # segments in the trajectory
    fraction: Probability  # progress within the current segment, 0..1
    segment_done: bool = False  # this sample closes the segment
    complete: bool = False  # the whole trajectory is done


class Intent(msgspec.Struct, frozen=True):
    name: Name
    confidence: Probability

    __deepcopy__ = _shared


class Entity(msgspec.Struct, frozen=True):
    entity: Name
    value: Text
    start: int | None = None
    end: int | None = None

    __deepcopy__ = _shared


class Utterance(Message, kw_only=True, frozen=True):
    """What the user said to the chatbot; ``intent`` present when it is a Rasa-style NLU parse result."""

    text: Text
    intent: Intent | None = None
    entities: tuple[Entity, ...] = ()


# "mitigation": stopped at a tightened snag, waiting for the mitigation decision (state s4).
ControllerMode = Literal["idle", "nominal", "compliant", "mitigation", "hri", "autonomous", "abort", "home"]
# The speeds the robot dresses at, fastest first: the world's truth differs between them, so the
# estimator learns and the verifier judges each apart (docs/runtime.md, "Beliefs per mode").
SpeedMode = Literal["nominal", "compliant"]
SPEED_MODES: tuple[SpeedMode, ...] = ("nominal", "compliant")


class ControllerState(Message, kw_only=True, frozen=True):
    """What the low-level controller is doing, including its own reactive behaviours."""

    mode: ControllerMode
    episode: NonNegInt
    speed_scale: NonNeg  # 1.0 nominal
    force_limit_n: NonNeg
    attempt: int = 0  # failed autonomous recovery attempts within the current snag
    # last low-level reactive behaviour that fired in this episode: "", "force_limit" (stop and back
    # off), "pain_slowdown", "pain_abort" (pain or "stop"), "discomfort_abort" (too many reports of
    # discomfort), "mitigation_timeout"
    reactive: Name = ""
    command_seq: int = -1  # the adapter command in force (-1: none, or stale)
    # the command in force as received was outside the controller's envelope: what it clamped
    envelope: Text = ""


class TaggedEvent(Message, kw_only=True, frozen=True):
    """A model-level observation made by the observer from raw inputs."""

    kind: Name  # snag_suspected, snag_detected, escalation, pain, stop, help_given, cannot_help, ...
    source: Literal["force", "chat", "controller", "trajectory"]
    value: float = 0.0  # e.g. filtered force magnitude, or intent confidence
    detail: Text = ""


class Transition(Message, kw_only=True, frozen=True):
    """An observed abstract transition s_i -> s_j of the paper's pDTMC (self-loops included)."""

    seq: NonNegInt
    src: StateIndex
    dst: StateIndex
    src_name: Name
    dst_name: Name
    cause: Name  # the event that made it observable
    # the speed the robot dressed at when this step began (the mode in force when its source state
    # was entered): the evidence is credited to that mode's beliefs
    mode: SpeedMode = "nominal"
    conforms: bool = True  # the verified model can make this step (else: observer/conformance says why)


class Conformance(Message, kw_only=True, frozen=True):
    """An observed step the verified model cannot make (``Transition.conforms`` is false for it)."""

    seq: NonNegInt  # the transition's
    src: StateIndex
    dst: StateIndex
    expected: tuple[StateIndex, ...]  # where the model could have gone instead
    cause: Name


class BranchPosterior(msgspec.Struct, frozen=True):
    """Dirichlet posterior over the branches of one state (aged pseudo-counts, prior included)."""

    state: StateIndex
    targets: tuple[StateIndex, ...]
    params: tuple[str, ...]  # parameter name of each branch ("" for the complement branch)
    alpha: tuple[NonNeg, ...]

    __deepcopy__ = _shared


class ModeBelief(msgspec.Struct, frozen=True):
    """What the robot would face at one speed: every parameter's estimate, with the posteriors the
    verifier draws from (a state learnt at every speed alike appears in each mode the same)."""

    mode: SpeedMode
    params: dict[str, Probability]
    observations: dict[str, NonNegInt]  # observations counted per state name, e.g. {"s0": 12}
    posteriors: tuple[BranchPosterior, ...] = ()

    __deepcopy__ = _shared


class Estimate(Message, kw_only=True, frozen=True):
    """Current beliefs at each speed mode, fastest first (``SPEED_MODES``)."""

    seq: NonNegInt
    modes: tuple[ModeBelief, ...]

    def belief(self, mode: str) -> ModeBelief:
        for b in self.modes:
            if b.mode == mode:
                return b
        raise KeyError(f"estimate {self.seq} has no belief for mode {mode!r}")


class Verdict(msgspec.Struct, frozen=True):
    name: Name  # "H1", ...
    text: Text
    value: float | None  # None when infinite (a diverging expected reward): JSON has no inf
    # the speed mode whose beliefs it was evaluated at: "what if the robot dresses at this speed"
    mode: SpeedMode = "nominal"
    bound_op: Name = ""  # "", "<", "<=", ">", ">="
    bound: float | None = None
    satisfied: bool | None = None
    margin: float | None = None  # distance to the bound, positive when satisfied
    confidence: float | None = None  # posterior probability that the requirement holds
    sensitive_to: Name = ""  # the parameter with the largest |d value / d p|
    gradient: dict[str, float] = {}

    __deepcopy__ = _shared


class VerdictSet(Message, kw_only=True, frozen=True):
    """All verdicts for one estimate update, plus the what-if values the adapter decides with."""

    estimate_seq: NonNegInt
    verdicts: tuple[Verdict, ...]  # every property at every speed mode, each mode's in turn
    # the success of a snag's mitigation with "HRI now" and "autonomous now"
    # ({"mitigation_success_hri": 0.9, "mitigation_success_autonomous": 0.7, "abort_share": 0.01}),
    # in the complete set with the posterior probability that each reaches the abort margin
    # ("confidence_hri", "confidence_autonomous")
    what_if: dict[str, float] = {}
    # True on the fast first set for an estimate: the same set with confidences follows
    confidence_pending: bool = False
    # the parameters whose estimate lies outside the region compile checked the chain on (the values
    # are exact there too, if not proven so symbolically)
    outside_region: tuple[str, ...] = ()

    def at(self, mode: str) -> dict[str, Verdict]:
        """The verdicts of one speed mode, by property name."""
        return {v.name: v for v in self.verdicts if v.mode == mode}


CommandAction = Literal["continue", "compliant", "hri", "autonomous", "abort"]
# the mitigations at a snag, as the what-if values name them ("mitigation_success_hri", ...)
MITIGATIONS: tuple[CommandAction, ...] = ("hri", "autonomous")


class Command(Message, kw_only=True, frozen=True):
    """An order to the low-level controller, with the reason that explains it."""

    seq: NonNegInt
    action: CommandAction
    speed_scale: Positive  # 0 would stop the robot where it stands: abort is the way to stop
    force_limit_n: Positive
    valid_for_s: Positive  # stale after this: the controller goes compliant
    reason: Text  # human readable: names the property, its value and bound
    property: Name = ""
    value: float | None = None
    bound: float | None = None


TOPIC_TYPES: dict[tuple[str, str], type[Message]] = {}


HEARTBEAT_S = 0.1  # every service's worker says it is working this often (wall time)


class Heartbeat(Message, kw_only=True, frozen=True):
    """A service's worker is working (``rad/<robot>/heartbeat/<service>``): sent from the worker's
    loop, so a stuck worker in a live process (whose liveliness token stays) falls silent.
    ``lag_ms``: how long the sample in hand waited in the worker's queue (0 when it is empty), so
    a worker that falls behind its inputs shows too."""

    service: Name
    handled: NonNegInt  # samples handled so far
    lag_ms: NonNeg = 0.0


class DependencyChange(Message, kw_only=True, frozen=True):
    """A watched service lost or back, as a watching service's runner told its logic, at
    ``stamp_ns`` on the logic's clock (``rad/<robot>/dependency/<watcher>``): published by the
    watcher, so a recording holds what it knew and when, and a replay tells the logic the same."""

    service: Name  # the watched service
    alive: bool
    why: Text = ""  # how it was lost: "liveliness", or "stale: ..."


class ServiceState(msgspec.Struct, kw_only=True, frozen=True):
    """What a service's state queryable answers, and what the recorder records
    (``rad/<robot>/state/<service>``) when it joins a running service or one appears, so a replay
    can start the service where it was.

    ``last_input``/``last_output``: per key, the ``digest`` of the last sample the service took
    from its queue and of the last it published, which tell a replay which recorded messages the
    snapshot already holds. ``in_flight``: offloaded work not yet published (answered at 0 unless
    it would wait too long; a snapshot with work in flight cannot be replayed from).

    Replicas of a service hand robots over with the same record, put on
    ``rad/<robot>/handoff/<service>`` by the robot's owner after each batch of outputs:
    ``replica`` says which, ``released`` that it gave the robot up (its last word on it)."""

    service: str
    robot: str
    counters: dict[str, Any]
    snapshot: dict[str, Any]
    last_input: dict[str, str] = msgspec.field(default_factory=dict)
    last_output: dict[str, str] = msgspec.field(default_factory=dict)
    in_flight: int = 0
    replica: str = ""  # the replica that owns the robot ("" when the service has no replicas)
    released: bool = False


def digest(payload: bytes) -> str:
    """A short fingerprint of a sample's bytes: which recorded message a service last saw."""
    return hashlib.blake2b(payload, digest_size=12).hexdigest()


def _register() -> None:
    from radrv.runtime import keys

    TOPIC_TYPES.update(
        {
            keys.WRENCH: Wrench,
            keys.TRAJECTORY: TrajectoryProgress,
            keys.UTTERANCE: Utterance,
            keys.CONTROLLER_STATE: ControllerState,
            keys.EVENT: TaggedEvent,
            keys.TRANSITION: Transition,
            keys.CONFORMANCE: Conformance,
            keys.ESTIMATE: Estimate,
            keys.VERDICT: VerdictSet,
            keys.COMMAND: Command,
        }
    )


_register()

_encoder = msgspec.json.Encoder()
_decoders: dict[type[Message], msgspec.json.Decoder[Any]] = {}


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


def decoder(cls: type[Message]) -> msgspec.json.Decoder[Any]:
    """The one typed decoder of a message type (built once: a Decoder compiles its type's checks)."""
    dec = _decoders.get(cls)
    if dec is None:
        dec = _decoders[cls] = msgspec.json.Decoder(cls)
    return dec


def decode(data: bytes, cls: type[Message]) -> Message:
    """Decode and validate; raises msgspec.ValidationError/DecodeError naming the field (``$.force.x``)."""
    msg: Message = decoder(cls).decode(data)
    return msg
