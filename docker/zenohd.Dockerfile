# The Zenoh router of docker/compose.yaml, `zenohd` 1.10.2 (the version the server's zenoh crate
# is), built from crates.io, for a machine that cannot pull `eclipse/zenoh:1.10.2`. The tests build
# it with the base images of docker/local-images.sh:
#
#   docker build $MLUAS_DOCKER_BUILD_ARGS -f docker/zenohd.Dockerfile -t mluas-local/zenohd:1.10.2 docker
#
# Its arguments are zenohd's, as the public image's are.

ARG RUST_IMAGE=rust:1.95-slim-bookworm
ARG RUN_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS build
# With the transport and the authentication the deployment uses (TCP, user and password; the ACL is
# the library's own), not the default's QUIC, TLS, WebSocket, UDP and public-key stacks: the cold
# build takes half the time. The public image has them all.
RUN cargo install --locked --root /out --no-default-features --features zenoh/transport_tcp,zenoh/auth_usrpwd \
        zenohd@1.10.2 \
    && rm -rf /usr/local/cargo/registry

FROM ${RUN_IMAGE}
COPY --from=build /out/bin/zenohd /usr/local/bin/zenohd
RUN useradd --system --uid 10002 zenohd
USER zenohd
EXPOSE 7447/tcp
ENTRYPOINT ["zenohd"]
