# mluas-server in a container: built with cargo in a full Rust image, run as a non-root user on a
# slim Debian. From the repository root:
#
#   docker build -f docker/Dockerfile -t mluas-server .
#   docker compose -f docker/compose.yaml up
#
# Not built on the development machine (it has no Docker engine); see README, "Docker".

# --- build ---------------------------------------------------------------------------------------
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# The workspace manifests first, so the dependency layer is cached while only sources change.
COPY Cargo.toml Cargo.lock ./
COPY protocol protocol
COPY sim sim
COPY server server
COPY batch batch
COPY cli cli
COPY clients/rust clients/rust
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin mluas-server \
    && install -D target/release/mluas-server /out/mluas-server

# --- run -----------------------------------------------------------------------------------------
FROM debian:bookworm-slim AS run
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /var/lib/mluas --create-home mluas
COPY --from=build /out/mluas-server /usr/local/bin/mluas-server
COPY docker/mluas.toml /etc/mluas/mluas.toml
USER mluas
WORKDIR /var/lib/mluas
# HTTP API, MAVLink UDP (ground stations send here and are answered), MAVLink TCP. (Zenoh goes
# through the router of docker/compose.yaml; the secrets are mounted under /run/secrets.)
EXPOSE 8080/tcp 14560/udp 5760/tcp
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/api/v1/health || exit 1
ENTRYPOINT ["mluas-server"]
CMD ["serve", "--config", "/etc/mluas/mluas.toml"]
