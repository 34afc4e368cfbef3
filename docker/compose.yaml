# A fallin swarm in containers: one zenoh router, the world, a recorder and ROBOTS identical robot replicas.
#
#   C="docker compose -f docker/compose.yaml --env-file docker/.env"
#   $C build                 # the one image, fallin:local (BASE_IMAGE: the image it starts FROM)
#   $C up -d                 # router, recorder, world, then the robots
#   $C wait world            # blocks until the run ends; its exit status is the world's (0 sorted and converged)
#   $C wait recorder         # the recording is finalized when the recorder has exited (0)
#   $C logs world            # the world's JSON summary is its last stdout line
#   $C down -v               # the router keeps running until this; -v also drops the recordings volume
#
# This is Compose v2 (`docker compose`); Compose v1 (`docker-compose` 1.x) rejects the top-level `name`.
# Every service runs the same image (docker/Dockerfile, ENTRYPOINT fallin); `command` is the fallin subcommand.
# Only the router builds it, so it is built once. The run (scenario, seed, profile, clock, name, number of robots)
# comes from docker/.env; a variable set in the shell wins over the file.
#
# The robots carry no id: each replica claims the lowest free id from the world, and writes it to a file in its
# container (--id-file), so that after a restart of that container it claims the same id again. `deploy.replicas`
# starts ROBOTS of them; a surplus replica (`--scale robot=N` with N > ROBOTS) is refused because the run is full
# and exits 0, and is not restarted.
#
# Order: zenoh clients fail at once when no router listens, so the router has a healthcheck (its port accepts
# connections) and every other service waits for it (depends_on: service_healthy). The world also waits until the
# recorder has opened its file, so the recording has the whole run. The robots start with the world and keep
# asking it for an id (--claim-timeout, 30 s). `restart: on-failure` brings back a robot whose process died or
# that gave up (no world in time, or the world was gone for a few seconds); Docker does not restart a container
# stopped with `docker kill` or `docker stop`. The world and the recorder are not restarted: each ends with the
# run (the world exits 0 sorted and converged, 1 not; the recorder 0 once its file is finalized, 2 if RUN names a
# recording that already exists), and a restart would start or record a second run under the same name.
#
# The router's port is not published: nothing in the swarm needs it. Add docker/publish.yaml
# (`-f docker/compose.yaml -f docker/publish.yaml`) to publish it on ROUTER_PUBLISH (127.0.0.1:7447 by default;
# 0.0.0.0:7447 lets robots on other hosts in). Robots, world or recorder on other hosts: set ROUTER_ENDPOINT
# (e.g. tcp/10.0.0.5:7447 or tls/router.lab:7447) and start only those services with --no-deps.

# The project name: containers fallin-router-1, fallin-robot-1..N, the volume fallin_recordings (`-p NAME` for a
# second swarm on the same host).
name: fallin

x-fallin: &fallin
  image: ${FALLIN_IMAGE:-fallin:local}
  init: true   # tini as PID 1: signals reach fallin, which stops cleanly on SIGTERM/SIGINT
  volumes:
    # zenoh configs (access control, passwords, TLS), read-only; see `fallin acl` and docker/.env.
    - ${ZENOH_CONFIG_DIR:-./zenoh}:/etc/fallin:ro

services:
  router:
    <<: *fallin
    # The one build of the image; the other services run the image it tags.
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
    # The official router works as well (same protocol, same port), in place of the three lines below:
    #   image: eclipse/zenoh:1.10.2
    #   command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    # It has no Python: replace the healthcheck (or drop it, use `condition: service_started` below and give the
    # world and the recorder `restart: on-failure` so they retry until the router listens).
    command: ["router", "--listen", "${ROUTER_LISTEN:-tcp/0.0.0.0:7447}"]
    environment:
      FALLIN_ZENOH_CONFIG: ${ROUTER_ZENOH_CONFIG:-}
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 5s
      retries: 30
      start_period: 30s
    restart: unless-stopped

  recorder:
    <<: *fallin
    command: ["record", "/data/${RUN:?set RUN in docker/.env}.mcap", "--run", "${RUN:?set RUN in docker/.env}"]
    environment:
      FALLIN_CONNECT: ${ROUTER_ENDPOINT:-tcp/router:7447}
      FALLIN_ZENOH_CONFIG: ${RECORDER_ZENOH_CONFIG:-}
    volumes:
      - ${ZENOH_CONFIG_DIR:-./zenoh}:/etc/fallin:ro
      - recordings:/data
    healthcheck:
      # Healthy once the file is open (the recorder subscribes right after creating it).
      test: ["CMD", "test", "-s", "/data/${RUN:?set RUN in docker/.env}.mcap"]
      interval: 1s
      timeout: 5s
      retries: 60
    depends_on:
      router:
        condition: service_healthy
    restart: "no"

  world:
    <<: *fallin
    command:
      - world
      - --scenario
      - ${SCENARIO:?set SCENARIO in docker/.env}
      - --seed
      - ${SEED:?set SEED in docker/.env}
      - --profile
      - ${PROFILE:?set PROFILE in docker/.env}
      - --controller
      - ${CONTROLLER:?set CONTROLLER in docker/.env}
      - --clock
      - ${CLOCK:?set CLOCK in docker/.env}
      - --run
      - ${RUN:?set RUN in docker/.env}
      - --robots
      - ${ROBOTS:?set ROBOTS in docker/.env}
      - --start-timeout
      - ${START_TIMEOUT:-120}
      - --json
    environment:
      FALLIN_CONNECT: ${ROUTER_ENDPOINT:-tcp/router:7447}
      FALLIN_ZENOH_CONFIG: ${WORLD_ZENOH_CONFIG:-}
    depends_on:
      router:
        condition: service_healthy
      recorder:
        condition: service_healthy
    restart: "no"

  robot:
    <<: *fallin
    # No --id and no FALLIN_ID: the replicas are identical, each claims a free id from the world (and the same one
    # again after a restart: the id file is in the container's own filesystem, which a restart keeps).
    command: ["robot", "--run", "${RUN:?set RUN in docker/.env}", "--id-file", "/tmp/fallin-robot.id"]
    environment:
      FALLIN_CONNECT: ${ROUTER_ENDPOINT:-tcp/router:7447}
      FALLIN_ZENOH_CONFIG: ${ROBOT_ZENOH_CONFIG:-}
    deploy:
      replicas: ${ROBOTS:?set ROBOTS in docker/.env}
    depends_on:
      router:
        condition: service_healthy
      world:
        condition: service_started
    restart: on-failure

volumes:
  # The recordings: /data/<RUN>.mcap. `docker compose ... run --rm --no-deps recorder info /data/<RUN>.mcap`
  # reads one in place; `docker compose ... cp recorder:/data/<RUN>.mcap .` copies it out.
  recordings:
