# Publishes the router's port on the host, for robots, a world or a recorder outside this compose project:
#
#   docker compose -f docker/compose.yaml -f docker/publish.yaml --env-file docker/.env up -d
#
# ROUTER_PUBLISH is the host address:port: this host only by default (127.0.0.1:7447), 0.0.0.0:7447 for every
# interface. docker/compose.yaml alone publishes nothing, so a router already listening on the host's 7447 does not
# stop the swarm from starting.
services:
  router:
    ports:
      - "${ROUTER_PUBLISH:-127.0.0.1:7447}:7447"
