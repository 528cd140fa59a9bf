# hexd: multi-stage build. Build in the official Rust image, run on slim Debian as a non-root user.
#   docker build -f docker/Dockerfile -t hexd .
#   docker run --rm -p 8080:8080 -p 14550:14550/udp hexd            # simulator
# The config is read from /etc/hexd/hexd.toml; mount your own there to run a real robot.

FROM rust:1.95-bookworm AS build
WORKDIR /src
# Cache dependencies: build against the manifests first (the root's and every crate's, with
# empty sources), then the real sources.
COPY Cargo.toml Cargo.lock ./
COPY crates/hexd-core/Cargo.toml crates/hexd-core/
COPY crates/hexd-drive/Cargo.toml crates/hexd-drive/
COPY crates/hexd-record/Cargo.toml crates/hexd-record/
COPY crates/hexd-control/Cargo.toml crates/hexd-control/
COPY crates/hexd-sim/Cargo.toml crates/hexd-sim/
COPY crates/hexd-links/Cargo.toml crates/hexd-links/
COPY crates/hexd-rig/Cargo.toml crates/hexd-rig/
COPY crates/hexd-bench/Cargo.toml crates/hexd-bench/
RUN mkdir src && echo 'fn main() {}' > src/main.rs && touch src/lib.rs \
    && for c in crates/*/; do mkdir "$c/src" && touch "$c/src/lib.rs"; done \
    && cargo build --release --locked \
    && rm -rf src crates/*/src
COPY src ./src
COPY crates ./crates
COPY api ./api
COPY config ./config
RUN touch src/main.rs src/lib.rs crates/*/src/lib.rs && cargo build --release --locked

FROM debian:bookworm-slim AS run
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates tini curl \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system hexd \
    && useradd --system --gid hexd --home-dir /var/lib/hexd --shell /usr/sbin/nologin hexd \
    && mkdir -p /etc/hexd /var/lib/hexd && chown hexd:hexd /var/lib/hexd
COPY --from=build /src/target/release/hexd /usr/local/bin/hexd
# Default config: the X-RHex file as shipped (HTTP on loopback, MAVLink on all interfaces); the
# CMD below makes both links listen on all interfaces inside the container.
COPY config/xrhex.toml /etc/hexd/hexd.toml
USER hexd
WORKDIR /var/lib/hexd
EXPOSE 8080/tcp 14550/udp
# /healthz needs no token; it answers once the HTTP API is up.
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/healthz >/dev/null || exit 1
ENTRYPOINT ["/usr/bin/tini", "--", "/usr/local/bin/hexd"]
CMD ["serve", "--sim", "--config", "/etc/hexd/hexd.toml", "--http-listen", "0.0.0.0:8080", "--mavlink-listen", "0.0.0.0:14550"]
