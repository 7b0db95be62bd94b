# The secured deployment (docs/security.md): mutual TLS, one identity per service and the router's
# access rules, all made by `radrv credentials deploy/credentials` (never committed). Run with
#   docker compose -f docker-compose.yml -f docker-compose.secure.yml up
# Each service connects over tls/ with its own credentials and mounts its own identity only; the
# certificate authority's key stays on the host. The files are private to whoever made them: the
# radrv containers run as uid 1000 (make them as that user, or chown them to it).
services:
  router:
    command: ["-c", "/credentials/router.json5"]
    working_dir: /credentials  # router.json5 names its files relative to it
    volumes:
      - ./deploy/credentials/router.json5:/credentials/router.json5:ro
      - ./deploy/credentials/users.txt:/credentials/users.txt:ro
      - ./deploy/credentials/router.pem:/credentials/router.pem:ro
      - ./deploy/credentials/router.key:/credentials/router.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  controller-r1:
    command: ["controller", "--robot", "r1", "--scenario", "snag_prone",
              "--connect", "tls/router:7447", "--config", "/config/radrv.toml",
              "--credentials", "/credentials/controller.credentials"]
    volumes:
      - ./deploy/credentials/controller.credentials:/credentials/controller.credentials:ro
      - ./deploy/credentials/controller.pem:/credentials/controller.pem:ro
      - ./deploy/credentials/controller.key:/credentials/controller.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  observer:
    command: ["observer", "--robots", "r1,*", "--connect", "tls/router:7447", "--config", "/config/radrv.toml",
              "--credentials", "/credentials/observer.credentials"]
    volumes:
      - ./deploy/credentials/observer.credentials:/credentials/observer.credentials:ro
      - ./deploy/credentials/observer.pem:/credentials/observer.pem:ro
      - ./deploy/credentials/observer.key:/credentials/observer.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  estimator:
    command: ["estimator", "--robots", "r1,*", "--connect", "tls/router:7447", "--config", "/config/radrv.toml",
              "--credentials", "/credentials/estimator.credentials"]
    volumes:
      - ./deploy/credentials/estimator.credentials:/credentials/estimator.credentials:ro
      - ./deploy/credentials/estimator.pem:/credentials/estimator.pem:ro
      - ./deploy/credentials/estimator.key:/credentials/estimator.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  verifier:
    command: ["verifier", "--robots", "r1,*", "--connect", "tls/router:7447", "--config", "/config/radrv.toml",
              "--credentials", "/credentials/verifier.credentials"]
    volumes:
      - ./deploy/credentials/verifier.credentials:/credentials/verifier.credentials:ro
      - ./deploy/credentials/verifier.pem:/credentials/verifier.pem:ro
      - ./deploy/credentials/verifier.key:/credentials/verifier.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  adapter:
    command: ["adapter", "--robots", "r1,*", "--connect", "tls/router:7447", "--config", "/config/radrv.toml",
              "--credentials", "/credentials/adapter.credentials"]
    volumes:
      - ./deploy/credentials/adapter.credentials:/credentials/adapter.credentials:ro
      - ./deploy/credentials/adapter.pem:/credentials/adapter.pem:ro
      - ./deploy/credentials/adapter.key:/credentials/adapter.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro

  recorder:
    command: ["record", "-o", "/recordings/session.mcap", "--connect", "tls/router:7447",
              "--config", "/config/radrv.toml", "--credentials", "/credentials/recorder.credentials"]
    volumes:
      - ./deploy/credentials/recorder.credentials:/credentials/recorder.credentials:ro
      - ./deploy/credentials/recorder.pem:/credentials/recorder.pem:ro
      - ./deploy/credentials/recorder.key:/credentials/recorder.key:ro
      - ./deploy/credentials/ca.pem:/credentials/ca.pem:ro
