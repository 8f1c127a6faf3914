# mluas-server in a container: built with cargo in a Rust image, run as a non-root user on a slim
# Debian. From the repository root:
#
#   docker build -f docker/Dockerfile -t mluas-server:0.3.0 .
#   docker compose -f docker/compose.yaml up
#
# The base images are build arguments with the public ones as defaults; a machine that reaches no
# registry makes its own with docker/local-images.sh and passes them (the tests do). Written for
# the classic builder and BuildKit alike (no cache mounts), so any Docker builds it.

ARG RUST_IMAGE=rust:1.95-slim-bookworm
ARG RUN_IMAGE=debian:bookworm-slim

# --- build ---------------------------------------------------------------------------------------
FROM ${RUST_IMAGE} AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY protocol protocol
COPY sim sim
COPY record record
COPY server server
COPY batch batch
COPY cli cli
COPY clients/rust clients/rust
COPY clients/python/native clients/python/native
RUN cargo build --release --locked --bin mluas-server \
    && install -D target/release/mluas-server /out/mluas-server \
    && rm -rf target /usr/local/cargo/registry
# The release profile keeps debug info for profiling; the image needs none of it.
RUN strip /out/mluas-server

# --- run -----------------------------------------------------------------------------------------
FROM ${RUN_IMAGE} AS run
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
