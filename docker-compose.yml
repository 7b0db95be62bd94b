# radrv over Docker: the eclipse/zenoh router and one container per service, all from one image.
# Every service is a Zenoh client of the router (no multicast: docker networks drop it).
# The robot's controller is r1's; the pipeline services serve r1 and any other robot that appears
# (--robots r1,*): another robot is one more controller (or bridge) container, nothing else.
# `radrv up` runs the same commands as local processes; tests/test_compose.py checks that.
# A service that starts before the router is listening exits at once (Zenoh cannot connect) and
# the restart policy starts it again; the controller's reactive behaviours need no other service.
x-radrv: &radrv
  build: .
  image: radrv:0.1.0
  depends_on: [router]
  restart: unless-stopped
  volumes:
    - ./deploy:/config:ro

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"
    restart: unless-stopped

  controller-r1:
    <<: *radrv
    command: ["controller", "--robot", "r1", "--scenario", "snag_prone",
              "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]

  observer:
    <<: *radrv
    command: ["observer", "--robots", "r1,*", "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]

  estimator:
    <<: *radrv
    command: ["estimator", "--robots", "r1,*", "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]

  verifier:
    <<: *radrv
    command: ["verifier", "--robots", "r1,*", "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]
    volumes:
      - ./deploy:/config:ro
      - radrv-cache:/home/radrv/.cache/radrv

  adapter:
    <<: *radrv
    command: ["adapter", "--robots", "r1,*", "--connect", "tcp/router:7447", "--config", "/config/radrv.toml"]

  # Every message of the session into ./recordings/session.mcap (open it in Foxglove, or
  # `radrv replay recordings/session.mcap --check`). It joins whenever it is up: unlike `radrv up
  # --record`, compose does not hold the robots back until the recorder is ready.
  recorder:
    <<: *radrv
    command: ["record", "-o", "/recordings/session.mcap", "--connect", "tcp/router:7447",
              "--config", "/config/radrv.toml"]
    volumes:
      - ./deploy:/config:ro
      - ./recordings:/recordings

volumes:
  radrv-cache:
