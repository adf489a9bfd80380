# railsweep on one Docker host: a zenoh router, the HTTP API with its coordinator, and workers.
#
#   RAILSWEEP_API_TOKEN=change-me docker compose up -d --build --scale worker=4
#   curl -H "Authorization: Bearer change-me" -H "Content-Type: application/json" \
#        --data @examples/small.json http://127.0.0.1:8000/v1/studies
#
# Containers have no UDP multicast: everyone connects to the router over TCP (tcp/zenoh:7447).
# Workers on other machines join with `railsweep worker --connect tcp/<docker-host>:7447`.

name: railsweep

# the API's coordinator and the workers must share the key namespace
x-railsweep-env: &railsweep-env
  RAILSWEEP_NAMESPACE: ${RAILSWEEP_NAMESPACE:-default}

services:
  zenoh:
    # keep this tag equal to the eclipse-zenoh version pinned in pyproject.toml
    image: eclipse/zenoh:1.10.2
    init: true
    restart: unless-stopped
    command:
      - "-l"
      - "tcp/0.0.0.0:7447"
      - "--no-multicast-scouting"
      # REST plugin on the container's loopback only: the healthcheck reads the admin space
      - "--rest-http-port=127.0.0.1:8000"
    environment:
      RUST_LOG: ${ZENOH_LOG:-info}
    ports:
      # loopback of the host by default; RAILSWEEP_ZENOH_BIND=0.0.0.0 lets workers on other
      # machines connect (the bus has no authentication: keep it on a trusted network)
      - "${RAILSWEEP_ZENOH_BIND:-127.0.0.1}:7447:7447/tcp"
    healthcheck:
      test: ["CMD-SHELL", "wget -q -O /dev/null http://127.0.0.1:8000/@/local/router || exit 1"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s

  api:
    build: .
    image: railsweep:0.1.0
    init: true
    restart: unless-stopped
    command:
      - "railsweep"
      - "serve"
      - "--host"
      - "0.0.0.0"
      - "--port"
      - "8000"
      - "--workers"
      - "0"
      - "--connect"
      - "tcp/zenoh:7447"
      - "--archive"
      - "/data/archive"
    environment:
      <<: *railsweep-env
      # empty means no authentication; set it whenever the port is reachable by others
      RAILSWEEP_API_TOKEN: ${RAILSWEEP_API_TOKEN:-}
    ports:
      # loopback of the host by default; RAILSWEEP_HTTP_BIND=0.0.0.0 (with a token) to share it
      - "${RAILSWEEP_HTTP_BIND:-127.0.0.1}:${RAILSWEEP_HTTP_PORT:-8000}:8000/tcp"
    volumes:
      - archive:/data/archive
    depends_on:
      zenoh:
        condition: service_healthy
    healthcheck:
      test:
        - "CMD"
        - "python"
        - "-c"
        - "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 10s

  worker:
    # no container_name and no ports: `docker compose up --scale worker=N` starts N of these
    build: .
    image: railsweep:0.1.0
    init: true
    restart: unless-stopped
    command: ["railsweep", "worker", "--connect", "tcp/zenoh:7447"]
    environment:
      <<: *railsweep-env
    depends_on:
      zenoh:
        condition: service_healthy
    # workers wait (with backoff) for the API's coordinator by themselves; after SIGTERM a worker
    # finishes its current chunk
    stop_grace_period: 30s

volumes:
  archive:
