# docker compose -f docker/compose.yaml up --build      (Compose v2)
# docker-compose -f docker/compose.yaml up --build      (Compose v1, Debian's docker-compose)
# `version` makes Compose v1 read the file as format 3 (without it, v1 reads the legacy
# format 1); Compose v2 ignores it with a notice.
version: "3.8"  # secrets need file format 3.1 or later
services:
  tdsteer:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8080:8080"
    environment:
      TDSTEER_DATABASE_URL: sqlite:///data/tdsteer.db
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
    healthcheck:
      test: ["CMD", "/usr/local/bin/tdsteer", "healthcheck"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

volumes:
  tdsteer-data:

secrets:
  tdsteer_api_keys:
    file: ./api_keys
