# The whole system in three containers (more with --scale worker=N), from the
# repository root:
#
#     docker compose -f docker/compose.yaml up
#
# then open the dashboard link the twin prints (`docker compose -f docker/compose.yaml
# logs twin`: "dashboard: http://127.0.0.1:8000/?token=..."); the 3D view is on 8080.
#
#   router    the zenoh router (eclipse/zenoh); the only door between the containers,
#             and for a tower bridge or another twin on 7447
#   emulator  the tower emulator: plays the car's hardware (`twin emulate`); add
#             "--cars", "N" to its command for N cars, and "--layout", "frames" for
#             one car frame a block instead of five sensor streams (a fifth of the
#             messages: what a worker carries most cars with)
#   twin      the twin server (`twin serve`): REST API, dashboard, 3D view; one of the
#             twin workers, so alone it follows every car on the bus
#   worker    more twin workers (`twin live --worker`), none by default: with
#             `--scale worker=N` the server and the N workers share the cars by
#             rendezvous hashing and take over a stopped one's (`twin fleet` shows who
#             follows what); the dashboard plots every car, and parameter changes
#             reach every worker over the bus
#
# The emulator and the twin are zenoh clients of the router (docker/bus.toml). A client
# that starts before the router listens exits at once; `restart: on-failure` retries.
# Ports are published on the host's loopback only; drop the "127.0.0.1:" to open them.
# Set TWIN_TOKEN in the shell to choose the token of the mutating endpoints (otherwise
# the twin prints a fresh one).

x-twin-image: &twin-image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: multi-twin:0.1.0

services:
  router:
    # the same zenoh release as the eclipse-zenoh Python package in the image
    # (ARG ZENOH_VERSION of docker/Dockerfile)
    image: eclipse/zenoh:1.10.1
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

  emulator:
    <<: *twin-image
    command: ["emulate", "--bus", "docker/bus.toml", "--hub", "tcp/router:7447"]
    init: true
    depends_on: [router]
    restart: on-failure

  twin:
    <<: *twin-image
    command: ["serve", "--host", "0.0.0.0", "--viser-host", "0.0.0.0",
              "--hub", "tcp/router:7447", "--bus", "docker/bus.toml", "--no-emulator",
              "--cars", "multi/*/*", "--worker", "--data-dir", "/data"]
    environment:
      - TWIN_TOKEN
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    volumes:
      - twin-data:/data
    init: true
    depends_on: [router]
    restart: on-failure

  worker:
    <<: *twin-image
    # the worker's id is <host>-<pid>: a container's host name is its own
    command: ["live", "--worker", "--hub", "tcp/router:7447", "--bus", "docker/bus.toml",
              "--cars", "multi/*/*"]
    init: true
    depends_on: [router]
    restart: on-failure
    deploy:
      replicas: 0

volumes:
  twin-data:
