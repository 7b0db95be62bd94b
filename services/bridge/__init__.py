"""The ROS 2 bridge: a robot's ROS topics on Zenoh in as radrv messages, commands, verdicts and the
HRI prompt out as ROS messages (``logic``)."""
