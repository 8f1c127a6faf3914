# The test clients of the deployment (tests/python/test_deployment.py) in a container of their own:
# Debian's Python with pymavlink, Zenoh and httpx pinned as tests/requirements.txt pins them. They
# reach the server and the router by their compose names, across the compose network.
ARG RUN_IMAGE=debian:bookworm-slim
FROM ${RUN_IMAGE}
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates curl iproute2 \
    && rm -rf /var/lib/apt/lists/*
# Debian's trust store (with whatever authorities the base image added) for pip, not pip's own.
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt PIP_DISABLE_PIP_VERSION_CHECK=1
COPY requirements.txt /tmp/requirements.txt
RUN python3 -m venv /opt/venv && /opt/venv/bin/pip install --no-cache-dir -r /tmp/requirements.txt
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /clients
COPY *.py /clients/
ENTRYPOINT ["python3"]
