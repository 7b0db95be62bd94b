"""radrv messages to ROS 2 messages and back, one ``Conversion`` per (ROS type, radrv type) pair.

Both directions are here so the bridge and the simulated robot (which speaks ROS like a real one)
share them, and a round trip can be tested. Stamps travel in ``std_msgs/Header``; where a ROS type
has no header the caller stamps (receive time). radrv's "none" values (``None``) are NaN in ROS
floats and -1 in ``Verdict.satisfied``; a ROS NaN or infinity becomes ``None`` where radrv allows
it, and is refused by the wire contract where it does not (a force must be a number).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from radrv.ros2.types import RosTypes
from radrv.runtime.messages import (
    Command,
    ControllerState,
    Intent,
    Message,
    TrajectoryProgress,
    Utterance,
    Vector3,
    Verdict,
    VerdictSet,
    Wrench,
)

NAN = float("nan")
ToRadrv = Callable[[Any, str, int], Message]  # (ROS message, robot, stamp_ns) -> radrv message
ToRos = Callable[[RosTypes, Message], Any]


@dataclass(frozen=True)
class Conversion:
    ros_type: str
    radrv_type: type[Message]
    to_radrv: ToRadrv
    to_ros: ToRos


def header_stamp(ros_msg: Any) -> int:
    """The message's header stamp in nanoseconds; 0 when it has no header or a zero stamp."""
    header = getattr(ros_msg, "header", None)
    if header is None:
        return 0
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _header(types: RosTypes, stamp_ns: int, frame_id: str = "") -> Any:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return types.make("std_msgs/msg/Header", stamp=types.make("builtin_interfaces/msg/Time", sec=sec,
                                                               nanosec=nanosec), frame_id=frame_id)


def _opt(x: float | None) -> float:
    return NAN if x is None else float(x)


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _vec(types: RosTypes, v: Vector3) -> Any:
    return types.make("geometry_msgs/msg/Vector3", x=v.x, y=v.y, z=v.z)


def _vec3(v: Any) -> Vector3:
    return Vector3(float(v.x), float(v.y), float(v.z))


# -- geometry_msgs/Wrench(Stamped) <-> Wrench -------------------------------------------------------

def _wrench_stamped_in(m: Any, robot: str, stamp: int) -> Message:
    return Wrench(robot=robot, stamp_ns=stamp, force=_vec3(m.wrench.force), torque=_vec3(m.wrench.torque),
                  frame_id=str(m.header.frame_id))


def _wrench_stamped_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, Wrench)
    return types.make("geometry_msgs/msg/WrenchStamped", header=_header(types, msg.stamp_ns, msg.frame_id),
                      wrench=_wrench_out(types, msg))


def _wrench_in(m: Any, robot: str, stamp: int) -> Message:
    return Wrench(robot=robot, stamp_ns=stamp, force=_vec3(m.force), torque=_vec3(m.torque))


def _wrench_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, Wrench)
    return types.make("geometry_msgs/msg/Wrench", force=_vec(types, msg.force),
                      torque=_vec(types, msg.torque))


# -- std_msgs/String <-> Utterance ------------------------------------------------------------------

class _NluResult(msgspec.Struct):
    """A Rasa-style parse result carried as JSON in a ``std_msgs/String``."""

    text: str
    intent: Intent | None = None


def _utterance_in(m: Any, robot: str, stamp: int) -> Message:
    """Plain text becomes an utterance; a JSON NLU result keeps its intent."""
    data = str(m.data)
    if data.lstrip().startswith("{"):
        try:
            nlu = msgspec.json.decode(data, type=_NluResult)
        except (msgspec.DecodeError, msgspec.ValidationError):
            pass
        else:
            return Utterance(robot=robot, stamp_ns=stamp, text=nlu.text, intent=nlu.intent)
    return Utterance(robot=robot, stamp_ns=stamp, text=data)


def _utterance_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, Utterance)
    text = msg.text if msg.intent is None else msgspec.json.encode(
        _NluResult(msg.text, msg.intent)).decode()
    return types.make("std_msgs/msg/String", data=text)


# -- radrv_msgs/DressingProgress <-> TrajectoryProgress -----------------------------------------------

def _progress_in(m: Any, robot: str, stamp: int) -> Message:
    return TrajectoryProgress(robot=robot, stamp_ns=stamp, episode=int(m.episode), segment=int(m.segment),
                              segments=int(m.segments), fraction=float(m.fraction),
                              segment_done=bool(m.segment_done), complete=bool(m.complete))


def _progress_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, TrajectoryProgress)
    return types.make("radrv_msgs/msg/DressingProgress", header=_header(types, msg.stamp_ns),
                      episode=msg.episode, segment=msg.segment, segments=msg.segments, fraction=msg.fraction,
                      segment_done=msg.segment_done, complete=msg.complete)


# -- radrv_msgs/ControllerState <-> ControllerState ----------------------------------------------------

def _state_in(m: Any, robot: str, stamp: int) -> Message:
    return ControllerState(robot=robot, stamp_ns=stamp, mode=str(m.mode), episode=int(m.episode),  # type: ignore[arg-type]
                           speed_scale=float(m.speed_scale), force_limit_n=float(m.force_limit_n),
                           attempt=int(m.attempt), reactive=str(m.reactive), command_seq=int(m.command_seq),
                           envelope=str(m.envelope))


def _state_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, ControllerState)
    return types.make("radrv_msgs/msg/ControllerState", header=_header(types, msg.stamp_ns), mode=msg.mode,
                      episode=msg.episode, speed_scale=msg.speed_scale, force_limit_n=msg.force_limit_n,
                      attempt=msg.attempt, reactive=msg.reactive, command_seq=msg.command_seq,
                      envelope=msg.envelope)


# -- radrv_msgs/Command <-> Command ------------------------------------------------------------------

def _command_in(m: Any, robot: str, stamp: int) -> Message:
    return Command(robot=robot, stamp_ns=stamp, seq=int(m.seq), action=str(m.action),  # type: ignore[arg-type]
                   speed_scale=float(m.speed_scale), force_limit_n=float(m.force_limit_n),
                   valid_for_s=float(m.valid_for_s), reason=str(m.reason), property=str(m.property),
                   value=_num(m.value), bound=_num(m.bound))


def _command_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, Command)
    return types.make("radrv_msgs/msg/Command", header=_header(types, msg.stamp_ns), seq=msg.seq,
                      action=msg.action, speed_scale=msg.speed_scale, force_limit_n=msg.force_limit_n,
                      valid_for_s=msg.valid_for_s, reason=msg.reason, property=msg.property,
                      value=_opt(msg.value), bound=_opt(msg.bound))


# -- radrv_msgs/VerdictSet <-> VerdictSet ----------------------------------------------------------------

_SATISFIED = {True: 1, False: 0, None: -1}


def _verdict_out(types: RosTypes, v: Verdict) -> Any:
    return types.make("radrv_msgs/msg/Verdict", name=v.name, text=v.text, mode=v.mode, value=_opt(v.value),
                      bound_op=v.bound_op, bound=_opt(v.bound), satisfied=_SATISFIED[v.satisfied],
                      margin=_opt(v.margin), confidence=_opt(v.confidence), sensitive_to=v.sensitive_to)


def _verdict_in(v: Any) -> Verdict:
    satisfied = {1: True, 0: False}.get(int(v.satisfied))
    # a mode that is no speed mode is refused by the wire contract (the bridge checks what it converts)
    return Verdict(name=str(v.name), text=str(v.text), value=_num(v.value),
                   mode=str(v.mode),  # type: ignore[arg-type]
                   bound_op=str(v.bound_op), bound=_num(v.bound), satisfied=satisfied, margin=_num(v.margin),
                   confidence=_num(v.confidence), sensitive_to=str(v.sensitive_to))


def _verdicts_in(m: Any, robot: str, stamp: int) -> Message:
    what_if = zip(m.what_if_names, m.what_if_values, strict=True)
    return VerdictSet(robot=robot, stamp_ns=stamp, estimate_seq=int(m.estimate_seq),
                      verdicts=tuple(_verdict_in(v) for v in m.verdicts),
                      what_if={str(k): float(x) for k, x in what_if},
                      confidence_pending=bool(m.confidence_pending),
                      outside_region=tuple(str(p) for p in m.outside_region))


def _verdicts_out(types: RosTypes, msg: Message) -> Any:
    assert isinstance(msg, VerdictSet)
    return types.make("radrv_msgs/msg/VerdictSet", header=_header(types, msg.stamp_ns),
                      estimate_seq=msg.estimate_seq, verdicts=[_verdict_out(types, v) for v in msg.verdicts],
                      what_if_names=list(msg.what_if),
                      what_if_values=np.array(list(msg.what_if.values()), dtype=np.float64),
                      confidence_pending=msg.confidence_pending, outside_region=list(msg.outside_region))


CONVERSIONS: tuple[Conversion, ...] = (
    Conversion("geometry_msgs/msg/WrenchStamped", Wrench, _wrench_stamped_in, _wrench_stamped_out),
    Conversion("geometry_msgs/msg/Wrench", Wrench, _wrench_in, _wrench_out),
    Conversion("std_msgs/msg/String", Utterance, _utterance_in, _utterance_out),
    Conversion("radrv_msgs/msg/DressingProgress", TrajectoryProgress, _progress_in, _progress_out),
    Conversion("radrv_msgs/msg/ControllerState", ControllerState, _state_in, _state_out),
    Conversion("radrv_msgs/msg/Command", Command, _command_in, _command_out),
    Conversion("radrv_msgs/msg/VerdictSet", VerdictSet, _verdicts_in, _verdicts_out),
)
# A field of a radrv message as a standard scalar, for controllers that take standard types only
SCALARS = {"std_msgs/msg/Float64": float, "std_msgs/msg/String": str}


def conversion(ros_type: str, radrv_type: type[Message]) -> Conversion | None:
    return next((c for c in CONVERSIONS if c.ros_type == ros_type and c.radrv_type is radrv_type), None)


def scalar(types: RosTypes, ros_type: str, value: Any) -> Any:
    """``std_msgs/Float64`` or ``std_msgs/String`` holding ``value``."""
    return types.make(ros_type, data=SCALARS[ros_type](value))
