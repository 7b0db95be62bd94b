"""The simulated robot as a ROS 2 robot: the same controller and world, speaking only ROS.

Its force samples, progress, controller state and the user's words leave as the topic map's ``in``
routes (CDR on the robot's Zenoh keys, as rmw_zenoh or a zenoh-bridge-ros2dds would carry them);
its commands arrive on the map's ``radrv_msgs/Command`` route. So with ``radrv up --ros`` everything
between the robot and radrv passes through ROS 2 encoding and the bridge, as on a real robot.
"""

from __future__ import annotations

from typing import Any

from radrv.ros2.codec import RosCodec
from radrv.ros2.convert import conversion
from radrv.ros2.topics import Route
from radrv.runtime import keys
from radrv.runtime.messages import Command
from radrv.runtime.processor import Output, Processor, RawSample
from radrv.services.controller.lowlevel import SimulatedController


class RosRobot(Processor):
    name = "controller"

    def __init__(self, controller: SimulatedController, codec: RosCodec) -> None:
        self.controller, self.codec = controller, codec
        self.tick_period_s = controller.tick_period_s
        self.watches, self.stale_after_s = controller.watches, controller.stale_after_s
        self.commands = self.command_routes(codec)
        if not self.commands:
            raise ValueError(f"{codec.map.path}: no radrv_msgs/msg/Command route out: the robot would hear "
                             "no command")
        self.raw_inputs = codec.listen(self.commands)
        self._raw: list[RawSample] = []

    @staticmethod
    def command_routes(codec: RosCodec) -> tuple[Route, ...]:
        """The map's routes that carry whole commands to the robot (not a scalar of them)."""
        return tuple(r for r in codec.map.outputs
                     if r.topic == keys.COMMAND and conversion(r.ros_type, Command) is not None)

    def tokens(self, zid: str) -> list[str]:
        return self.codec.tokens(zid, self.codec.map.inputs, self.commands)

    def _as_ros(self, outputs: list[Output]) -> list[Output]:
        for topic, msg in outputs:
            for route in self.codec.map.inputs:
                if route.topic == topic:
                    self._raw.append(self.codec.sample(route, msg))
        return []

    def tick(self, now_ns: int) -> list[Output]:
        return self._as_ros(self.controller.tick(now_ns))

    def handle_raw(self, key: str, payload: bytes, attachment: bytes | None, now_ns: int) -> list[Output]:
        got = self.codec.receive(key, payload, attachment, self.controller.robot, now_ns)
        return self._as_ros(self.controller.handle(keys.COMMAND, got.message))

    def dependency(self, service: str, alive: bool, now_ns: int, why: str = "liveliness") -> list[Output]:
        return self._as_ros(self.controller.dependency(service, alive, now_ns, why))

    def raw_outputs(self) -> list[RawSample]:
        out, self._raw = self._raw, []
        return out

    def snapshot(self) -> dict[str, Any]:
        return self.controller.snapshot()
