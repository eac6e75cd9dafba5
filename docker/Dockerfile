# syntax=docker/dockerfile:1
# Build from the repository root:  docker build -f docker/Dockerfile -t tdsteer .
# Works with BuildKit and with the legacy builder (no cache mounts); the root .dockerignore
# keeps target/ and .git out of the context.

# ---- Dependencies: built once per change of Cargo.toml / Cargo.lock ----------------------
FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
# Stub targets with the manifest's names, so that this layer compiles every dependency and
# is reused as long as the manifest and the lock file are unchanged.
RUN mkdir -p src benches \
    && echo 'fn main() {}' > src/main.rs \
    && touch src/lib.rs \
    && for b in $(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | tail -n +2); do \
         echo 'fn main() {}' > "benches/$b.rs"; done \
    && cargo build --profile dist --locked --bin tdsteer \
    && rm -rf src benches target/dist/deps/tdsteer-* target/dist/deps/libtdsteer-* \
       target/dist/.fingerprint/tdsteer-*

# ---- The service ------------------------------------------------------------------------
COPY src ./src
COPY migrations ./migrations
COPY examples ./examples
COPY benches ./benches
RUN cargo build --profile dist --locked --bin tdsteer \
    && mkdir -p /out/data \
    && cp target/dist/tdsteer /out/tdsteer \
    && printf 'root:x:0:0:root:/root:/sbin/nologin\ntdsteer:x:10001:10001:tdsteer:/data:/sbin/nologin\n' > /out/passwd \
    && printf 'root:x:0:\ntdsteer:x:10001:\n' > /out/group

# ---- Runtime: glibc and libgcc only (distroless), the stripped binary, about 35 MB ------
FROM gcr.io/distroless/cc-debian12
COPY --from=build /out/passwd /etc/passwd
COPY --from=build /out/group /etc/group
COPY --from=build --chown=10001:10001 /out/data /data
COPY --from=build /out/tdsteer /usr/local/bin/tdsteer
USER tdsteer
VOLUME ["/data"]
# 0.0.0.0 is not loopback: `serve` refuses to start without API keys. Mount the keys file
# as a secret and point TDSTEER_API_KEYS_FILE at it (docker/compose.yaml does), or pass
# TDSTEER_API_KEYS; TDSTEER_INSECURE_NO_AUTH=true runs without keys (anyone who reaches
# the port can then read and delete everything).
ENV TDSTEER_DATABASE_URL=sqlite:///data/tdsteer.db \
    TDSTEER_ADDR=0.0.0.0:8080 \
    RUST_LOG=info
EXPOSE 8080
# No shell or curl in the image: the binary probes its own /readyz.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s \
    CMD ["/usr/local/bin/tdsteer", "healthcheck"]
ENTRYPOINT ["/usr/local/bin/tdsteer"]
CMD ["serve"]
