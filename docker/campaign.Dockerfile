# A node of the campaign cluster of docker/campaign.yaml: the server's image with Debian's Python,
# Ray and the mluas Python package (the driver, `mluas campaign --ray`), so that every node runs the
# shards' `mluas-server campaign --shard K/N` with the same binary. From the repository root, once
# the server's image is built:
#
#   docker compose -f docker/campaign.yaml build
#
# SERVER_IMAGE is the server's image (docker/Dockerfile, mluas-server:0.3.0 by default), and
# RUST_IMAGE the image its build stage uses: the mluas package's native module is built there.

ARG RUST_IMAGE=rust:1.95-slim-bookworm
ARG SERVER_IMAGE=mluas-server:0.3.0

# --- the mluas wheel: its native module (clients/python/native) built from the workspace ----------
FROM ${RUST_IMAGE} AS wheel
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY protocol protocol
COPY sim sim
COPY record record
COPY server server
COPY batch batch
COPY cli cli
COPY clients/rust clients/rust
COPY clients/python clients/python
# As a user installs it (pip builds it with maturin, pinned in its pyproject.toml), as a wheel.
RUN python3 -m venv /opt/build \
    && /opt/build/bin/pip wheel --no-cache-dir --no-deps ./clients/python -w /wheels \
    && rm -rf target /usr/local/cargo/registry

# --- the node --------------------------------------------------------------------------------------
FROM ${SERVER_IMAGE}
USER root
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv \
    && rm -rf /var/lib/apt/lists/*
# Debian's trust store (with whatever authorities the base image added) for pip, not pip's own.
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt PIP_DISABLE_PIP_VERSION_CHECK=1
COPY docker/campaign-requirements.txt /tmp/requirements.txt
RUN python3 -m venv /opt/venv && /opt/venv/bin/pip install --no-cache-dir -r /tmp/requirements.txt
COPY --from=wheel /wheels /tmp/wheels
RUN /opt/venv/bin/pip install --no-cache-dir --no-deps /tmp/wheels/mluas-*.whl && rm -rf /tmp/wheels
# The shipped campaigns, and the volume every node shares: campaign files in, shards and results out.
COPY inputs/campaigns /etc/mluas/campaigns
RUN mkdir -p /campaigns && chown mluas /campaigns
ENV PATH=/opt/venv/bin:$PATH RAY_USAGE_STATS_ENABLED=0
USER mluas
WORKDIR /campaigns
# Not a server: no HTTP health route here (Ray's own `ray status` tells the cluster's).
HEALTHCHECK NONE
ENTRYPOINT []
CMD ["ray", "start", "--head", "--num-cpus=0", "--block"]
