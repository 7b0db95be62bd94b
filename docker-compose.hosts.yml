# Services and robots on different hosts, each a client of its local Zenoh router, the routers
# connected (docs/runtime.md, "Several hosts"). Here both "hosts" are on one compose network:
#   docker compose -f docker-compose.yml -f docker-compose.hosts.yml up
# router-robots stands for the router on the robots' side (a robot's own, e.g. rmw_zenohd), the
# base file's router for the one beside the services; it connects to the robots' router, and Zenoh
# routes between them. Across real machines, put each router's address in the other's endpoints.
services:
  router-robots:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7448", "--no-multicast-scouting"]
    restart: unless-stopped

  router:
    command: ["--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router-robots:7448", "--no-multicast-scouting"]
    depends_on: [router-robots]

  controller-r1:
    command: ["controller", "--robot", "r1", "--scenario", "snag_prone",
              "--connect", "tcp/router-robots:7448", "--config", "/config/radrv.toml"]
    depends_on: [router-robots]
