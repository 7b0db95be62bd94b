# The simulated robot speaking ROS 2 (rmw_zenoh keys, CDR, attachments) and the bridge that
# translates, as `radrv up --ros` runs them (docs/ros2.md). Run with
#   docker compose -f docker-compose.yml -f docker-compose.ros.yml up
# On a real robot, leave controller-r1 out and point the bridge at the robot's Zenoh router.
services:
  controller-r1:
    command: ["controller", "--robot", "r1", "--scenario", "snag_prone",
              "--connect", "tcp/router:7447", "--config", "/config/radrv.toml", "--ros"]

  bridge-r1:
    build: .
    image: radrv:0.1.0
    depends_on: [router]
    restart: unless-stopped
    volumes:
      - ./deploy:/config:ro
    command: ["bridge", "--robot", "r1", "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]
