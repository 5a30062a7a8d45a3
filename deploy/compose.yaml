# oda on one Docker host (or a swarm): router, learner, one depth replica, N actors.
# UNTESTED: Docker could not run on the machine where this was written (no daemon).
#
# Before `docker compose -f deploy/compose.yaml up`:
#   oda certs --out deploy/etc/certs --host router --host localhost --actors 1
#   cp deploy/*.json5 deploy/etc/ and put each identity's password from
#   deploy/etc/certs/users.txt into learner.json5, depthsvc.json5, actor-0.json5
#   (paths inside the containers are /etc/oda/certs/..., as in the files;
#   the clients' endpoint is tls/router:7447, the router service's name).
# Each actor identity needs its own certificate and password, so more actors means more
# `actor-N` services (copy the actor service below), not `--scale`.
name: oda

x-oda: &oda
  image: oda:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  volumes:
    - ./etc:/etc/oda:ro
  environment:
    ODA_RUN: default
  restart: unless-stopped

services:
  router:
    <<: *oda
    command: ["router", "--zenoh-config", "/etc/oda/router.json5", "--acl", "--acl-run", "default"]
    ports:
      - "7447:7447"

  learner:
    <<: *oda
    command: ["learner", "--run", "default", "--zenoh-config", "/etc/oda/learner.json5", "--connect", "tls/router:7447"]
    volumes:
      - ./etc:/etc/oda:ro
      - learner-data:/var/lib/oda
    depends_on: [router]

  depthsvc:
    <<: *oda
    command: ["depthsvc", "--run", "default", "--zenoh-config", "/etc/oda/depthsvc.json5", "--connect", "tls/router:7447"]
    depends_on: [router]

  actor-0:
    <<: *oda
    # A fresh actor id per start (see deploy/README.md): identity actor-0 + a suffix.
    entrypoint: ["/bin/sh", "-c"]
    command: ["exec oda actor --run default --name actor-0-$$(date +%s) --depth svc --zenoh-config /etc/oda/actor-0.json5 --connect tls/router:7447"]
    depends_on: [router]

volumes:
  learner-data:
