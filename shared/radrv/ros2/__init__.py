"""ROS 2 without ROS: message types and CDR (through rosbags), the two Zenoh wire flavours a ROS 2
robot speaks (rmw_zenoh, zenoh-bridge-ros2dds), and the conversions to and from radrv's messages."""
