# hexd on the built-in simulator, HTTP API on :8080 and MAVLink on :14550/udp.
#   docker compose -f docker/compose.yaml up --build
# HTTP is published on the host's loopback only. To publish it beyond, set `http.token` in the
# mounted config first and start with HEXD_HTTP_BIND=0.0.0.0 HEXD_TOKEN_SET=yes (compose
# refuses to start when HEXD_HTTP_BIND is set without HEXD_TOKEN_SET). MAVLink is published
# on all interfaces, unsigned: set `mavlink.signing_key` in the config to sign it.
services:
  hexd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: hexd:latest
    command:
      - serve
      - --sim
      - --config
      - /etc/hexd/hexd.toml
      - --http-listen
      - 0.0.0.0:8080
      - --mavlink-listen
      - 0.0.0.0:14550
    volumes:
      - ../config/xrhex.toml:/etc/hexd/hexd.toml:ro
    ports:
      - "${HEXD_HTTP_BIND:-127.0.0.1}:8080:8080/tcp"
      - "14550:14550/udp"
    environment:
      RUST_LOG: info
      # Interpolation fails (compose refuses to start) when HEXD_HTTP_BIND is set without
      # HEXD_TOKEN_SET: HTTP beyond loopback needs `http.token` in the mounted config.
      HEXD_TOKEN_SET: "${HEXD_HTTP_BIND:+${HEXD_TOKEN_SET:?set http.token in the mounted config, then HEXD_TOKEN_SET=yes, before publishing HTTP beyond loopback}}"
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 10s
