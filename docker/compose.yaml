# docker compose -f docker/compose.yaml up --build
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
    restart: unless-stopped

volumes:
  tdsteer-data:
