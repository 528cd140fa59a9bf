# hexd on the built-in simulator, HTTP API on :8080 and MAVLink on :14550/udp.
#   docker compose -f docker/compose.yaml up --build
# Published beyond localhost: set `http.token` in the mounted config to require a bearer token
# on the HTTP API (hexd warns at start when it listens beyond loopback without one).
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
      - "8080:8080/tcp"
      - "14550:14550/udp"
    environment:
      RUST_LOG: info
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 10s
