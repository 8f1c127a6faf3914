# mluas-server beside a Zenoh router, protected (README, Access). From the repository root:
#
#   sh docker/make-secrets.sh                  # once: ./secrets/{api_token,signing_passphrase,zenoh_*}
#   docker compose -f docker/compose.yaml up --build
#
# The images are public ones by default; a machine that reaches no registry sets ZENOH_IMAGE,
# RUST_IMAGE and RUN_IMAGE to images of its own (docker/local-images.sh, docker/zenohd.Dockerfile).
#
# Then: HTTP on localhost:8080 (changes with `Authorization: Bearer $(cat secrets/api_token)`),
# MAVLink on udp 14560 and tcp 5760 (changes signed with the passphrase in
# secrets/signing_passphrase, e.g. MAVProxy's `signing key <passphrase>`), Zenoh through the
# router on localhost:7447 as user `viewer` or `operator` with the password in secrets/zenoh_<user>.
# MLUAS_HTTP_PORT, MLUAS_MAVLINK_PORT, MLUAS_MAVLINK_TCP_PORT and MLUAS_ZENOH_PORT move the host's
# side of those ports (the tests use free ones). The telemetry log is kept in the volume `state`.

services:
  zenohd:
    image: ${ZENOH_IMAGE:-eclipse/zenoh:1.10.2}
    command:
      - "--config=/etc/zenoh/protected.json5"
      - "--cfg=transport/auth/usrpwd/dictionary_file:\"/run/secrets/zenoh_users\""
      - "--listen=tcp/0.0.0.0:7447"
      - "--no-multicast-scouting"
    volumes:
      - "../docs/zenoh/protected.json5:/etc/zenoh/protected.json5:ro"
    secrets:
      - zenoh_users
    ports:
      - "${MLUAS_ZENOH_PORT:-7447}:7447/tcp"
    # zenohd as PID 1 would ignore SIGTERM (a stop or restart would wait 10 s for the kill): an init
    # process passes the signal on.
    init: true
    restart: unless-stopped

  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        RUST_IMAGE: ${RUST_IMAGE:-rust:1.95-slim-bookworm}
        RUN_IMAGE: ${RUN_IMAGE:-debian:bookworm-slim}
    image: mluas-server:0.3.0
    command: ["serve", "--config", "/etc/mluas/mluas.toml", "--zenoh-connect", "tcp/zenohd:7447"]
    environment:
      MLUAS_LOG: info
    secrets:
      - api_token
      - signing_passphrase
      - zenoh_server
    depends_on:
      - zenohd
    ports:
      - "${MLUAS_HTTP_PORT:-8080}:8080/tcp"
      - "${MLUAS_MAVLINK_PORT:-14560}:14560/udp"
      - "${MLUAS_MAVLINK_TCP_PORT:-5760}:5760/tcp"
    volumes:
      - "state:/var/lib/mluas"
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/api/v1/health"]
      interval: 10s
      timeout: 3s
      start_period: 5s
      retries: 3
    restart: unless-stopped

# The server's working directory: the telemetry log (mluas.toml's mavlink.tlog) outlives the container.
volumes:
  state:

# Bind-mounted from ./secrets (compose keeps the files' modes: make-secrets.sh makes them readable
# in a directory only its owner can enter, so the container's unprivileged user can read them).
secrets:
  api_token:
    file: ../secrets/api_token
  signing_passphrase:
    file: ../secrets/signing_passphrase
  zenoh_server:
    file: ../secrets/zenoh_server
  zenoh_users:
    file: ../secrets/zenoh_users
