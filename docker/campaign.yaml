# Campaigns on a Ray cluster in containers: a head (no CPUs of its own: it only schedules and runs
# the driver) and two workers of one CPU each, sharing the volume `campaigns` at /campaigns, where
# each shard writes its rows and the driver merges them. From the repository root:
#
#   docker compose -f docker/compose.yaml build server   # the server's image, once
#   sh docker/make-secrets.sh                            # once: ./secrets/ray_auth_token among them
#   docker compose -f docker/campaign.yaml up -d --build
#   docker compose -f docker/campaign.yaml exec head \
#       mluas campaign --config /etc/mluas/campaigns/mass_wind.toml --out /campaigns/mass_wind --ray auto
#   docker cp "$(docker compose -f docker/campaign.yaml ps -q head)":/campaigns/mass_wind ./mass_wind
#
# A worker lost mid-campaign is survived: Ray runs its shard again on another node (max_retries=2),
# and the shard resumes from the rows it recorded on the volume. On several hosts the volume must be
# one every host mounts at /campaigns (NFS, say); here it is the engine's local volume.
# `--scale worker=N` changes the number of workers; SERVER_IMAGE the server image they are built on.

x-node: &node
  image: mluas-campaign:0.3.0
  shm_size: 512m
  volumes:
    - "campaigns:/campaigns"
  # Ray's token authentication (on by default): a node, or a driver, without the token is refused.
  secrets:
    - ray_auth_token
  environment:
    RAY_AUTH_TOKEN_PATH: /run/secrets/ray_auth_token

services:
  head:
    <<: *node
    build:
      context: ..
      dockerfile: docker/campaign.Dockerfile
      args:
        SERVER_IMAGE: ${SERVER_IMAGE:-mluas-server:0.3.0}
        RUST_IMAGE: ${RUST_IMAGE:-rust:1.95-slim-bookworm}
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=0", "--include-dashboard=false",
              "--disable-usage-stats", "--object-store-memory=100000000", "--block"]

  worker:
    <<: *node
    command: ["ray", "start", "--address=head:6379", "--num-cpus=1", "--disable-usage-stats",
              "--object-store-memory=100000000", "--block"]
    depends_on:
      - head
    deploy:
      replicas: 2
    restart: on-failure

volumes:
  campaigns:

secrets:
  ray_auth_token:
    file: ../secrets/ray_auth_token
