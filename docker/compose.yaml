# docker compose -f docker/compose.yaml up --build --scale worker=4   (Compose v2)
# docker-compose -f docker/compose.yaml up --build --scale worker=4   (Compose v1)
#
# PostgreSQL holds the job queue and every run's result; `serve` answers the API (and keeps
# evaluations and driver profiles in its SQLite volume: they are not in PostgreSQL yet) and
# runs no simulations (`--workers 0`); each `worker` replica claims runs with its own
# threads. Kill or scale replicas at any time: a run whose worker stops renewing its lease
# (30 s) is claimed again by another. See docs/scale-out.md.
#
# Not run here: the development machine has no container engine that can pull images. The
# same processes are started directly by tests/it/postgres_jobs.rs against a real server.
#
# `version` makes Compose v1 read the file as format 3; Compose v2 ignores it with a notice.
version: "3.8"  # secrets need file format 3.1 or later
services:
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: tdsteer
      POSTGRES_PASSWORD: tdsteer-change-me
      POSTGRES_DB: tdsteer
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "tdsteer", "-d", "tdsteer"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  serve:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["serve", "--workers", "0"]
    ports:
      - "127.0.0.1:8080:8080"
    environment:
      TDSTEER_DATABASE_URL: sqlite:///data/tdsteer.db
      TDSTEER_JOBS_DATABASE_URL: postgres://tdsteer:tdsteer-change-me@postgres:5432/tdsteer
      TDSTEER_DATABASE_SCHEMA: tdsteer
      TDSTEER_ADDR: 0.0.0.0:8080
      TDSTEER_RETAIN_EVALUATIONS: 30d
      # The admitted keys' hashes, from the secret below. Make one with
      #   cargo run --release -- keys new --scope write --label me
      # give its first line (the key) to the client and append its second line to
      # docker/api_keys (git ignores that file).
      TDSTEER_API_KEYS_FILE: /run/secrets/tdsteer_api_keys
      # Host names clients use to reach the service (the port is ignored).
      TDSTEER_ALLOWED_HOSTS: localhost,127.0.0.1,::1,tdsteer
      # For a quick local try without keys, comment out TDSTEER_API_KEYS_FILE and the
      # secrets below and uncomment this line. Then ANYONE WHO REACHES THE PORT CAN READ
      # AND DELETE EVERYTHING; the port above is published on 127.0.0.1 only for that reason.
      # TDSTEER_INSECURE_NO_AUTH: "true"
    secrets:
      - tdsteer_api_keys
    volumes:
      - tdsteer-data:/data
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "/usr/local/bin/tdsteer", "healthcheck"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    # One thread per core the container is given; set TDSTEER_WORKER_THREADS to pin it.
    command: ["worker"]
    environment:
      TDSTEER_JOBS_DATABASE_URL: postgres://tdsteer:tdsteer-change-me@postgres:5432/tdsteer
      TDSTEER_DATABASE_SCHEMA: tdsteer
      TDSTEER_LEASE: 30s
      TDSTEER_HEARTBEAT: 10s
    depends_on:
      postgres:
        condition: service_healthy
    restart: unless-stopped

volumes:
  tdsteer-data:
  postgres-data:

secrets:
  tdsteer_api_keys:
    file: ./api_keys
