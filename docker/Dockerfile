# syntax=docker/dockerfile:1
# Build from the repository root:  docker build -f docker/Dockerfile -t tdsteer .

FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY migrations ./migrations
COPY benches ./benches
COPY tests ./tests
RUN cargo build --release --locked --bin tdsteer

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin tdsteer \
    && mkdir -p /data \
    && chown tdsteer:tdsteer /data
COPY --from=build /src/target/release/tdsteer /usr/local/bin/tdsteer
USER tdsteer
VOLUME ["/data"]
ENV TDSTEER_DATABASE_URL=sqlite:///data/tdsteer.db \
    TDSTEER_ADDR=0.0.0.0:8080 \
    RUST_LOG=info
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=2s --start-period=5s \
    CMD curl -fsS http://127.0.0.1:8080/readyz || exit 1
ENTRYPOINT ["/usr/local/bin/tdsteer"]
CMD ["serve"]
