# docker compose -f docker/compose.yaml up --build      (Compose v2)
# docker-compose -f docker/compose.yaml up --build      (Compose v1, Debian's docker-compose)
# `version` makes Compose v1 read the file as format 3 (without it, v1 reads the legacy
# format 1); Compose v2 ignores it with a notice.
version: "3.8"
services:
  tdsteer:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
    environment:
      TDSTEER_DATABASE_URL: sqlite:///data/tdsteer.db
      TDSTEER_ADDR: 0.0.0.0:8080
      TDSTEER_RETAIN_EVALUATIONS: 30d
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
