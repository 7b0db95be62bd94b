"""ROS 2 message types for radrv: the standard ones (rosbags' typestores) and ``radrv_msgs``, read
from the ``.msg`` files shipped in the package (the ROS 2 interface package a robot workspace
builds), plus any directory of custom ``.msg`` files a topic map names.

Every type is known by its ROS name (``geometry_msgs/msg/WrenchStamped``); ``dds_name`` is the name
rmw_zenoh puts in its keys and ``type_hash`` the RIHS01 hash of its definition (REP 2016).
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from radrv.errors import RadrvError

DISTROS = ("humble", "jazzy", "kilted", "rolling")
NO_HASH = "TypeHashNotSupported"  # what Humble's rmw_zenoh writes instead of a type hash
RADRV_MSGS = "radrv_msgs"


def shipped_msgs() -> Path:
    """The ``radrv_msgs`` interface package shipped with radrv (``ros2/radrv_msgs`` in the repo)."""
    return Path(str(resources.files("radrv") / "data" / "ros2" / RADRV_MSGS))


class RosTypes:
    """The types one ROS 2 distribution knows, radrv's own and a topic map's custom ones included."""

    def __init__(self, distro: str = "jazzy", msg_dirs: Sequence[Path] = ()) -> None:
        from rosbags.typesys import Stores, get_typestore

        if distro not in DISTROS:
            raise RadrvError(f"unknown ROS 2 distribution {distro!r} (known: {', '.join(DISTROS)})")
        self.distro = distro
        # rosbags has no store for Kilted or Rolling yet: their standard messages are Jazzy's
        self.store = get_typestore(Stores.ROS2_HUMBLE if distro == "humble" else Stores.ROS2_JAZZY)
        for directory in (shipped_msgs(), *msg_dirs):
            self.register_dir(directory)

    def register_dir(self, directory: Path) -> None:
        """Every ``<package>/msg/<Name>.msg`` under ``directory`` (a package, or its ``msg``
        folder); errors name the file."""
        from rosbags.typesys import get_types_from_msg

        msg_dir = directory / "msg" if (directory / "msg").is_dir() else directory
        files = sorted(msg_dir.glob("*.msg"))
        if not files:
            raise RadrvError(f"{directory}: no .msg files")
        package = msg_dir.parent.name if msg_dir.name == "msg" else directory.name
        types: dict[str, Any] = {}
        for file in files:
            name = f"{package}/msg/{file.stem}"
            try:
                types.update(get_types_from_msg(file.read_text(), name))
            except Exception as err:  # rosbags' parser raises its own error types
                raise RadrvError(f"{file}: not a ROS 2 message definition: {err}") from None
        try:
            self.store.register(types)
        except Exception as err:
            raise RadrvError(f"{directory}: cannot register its messages: {err}") from None

    def known(self, ros_type: str) -> bool:
        return ros_type in self.store.fielddefs

    def type_hash(self, ros_type: str) -> str:
        """``RIHS01_<sha256>`` of the type's definition; Humble has none."""
        return NO_HASH if self.distro == "humble" else self.store.hash_rihs01(ros_type)

    def make(self, ros_type: str, **fields: Any) -> Any:
        return self.store.types[ros_type](**fields)

    def serialize(self, msg: Any, ros_type: str) -> bytes:
        """Little-endian CDR with its 4-byte encapsulation header, as rmw_zenoh and DDS send it."""
        return bytes(self.store.serialize_cdr(msg, ros_type))

    def deserialize(self, data: bytes, ros_type: str) -> Any:
        """The decoded message; ``ValueError`` naming the type for bytes that are not one."""
        try:
            return self.store.deserialize_cdr(data, ros_type)
        except Exception as err:  # short, cut or garbled CDR raises struct/index/unicode errors
            raise ValueError(f"not a CDR {ros_type}: {type(err).__name__}: {err}") from None


def dds_name(ros_type: str) -> str:
    """The DDS type name rmw_zenoh keys carry: ``geometry_msgs/msg/WrenchStamped`` becomes
    ``geometry_msgs::msg::dds_::WrenchStamped_``."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"
