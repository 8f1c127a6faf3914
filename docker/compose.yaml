# mluas-server beside a Zenoh router. From the repository root:
#
#   docker compose -f docker/compose.yaml up --build
#
# Then: HTTP on localhost:8080, MAVLink on udp 14560 and tcp 5760 (e.g.
# `mavproxy.py --master=tcp:127.0.0.1:5760`), Zenoh through the router on localhost:7447.
name: mluas

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447/tcp"
    restart: unless-stopped

  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: mluas-server:0.1.0
    command: ["serve", "--config", "/etc/mluas/mluas.toml", "--zenoh-connect", "tcp/zenohd:7447"]
    environment:
      MLUAS_LOG: info
    depends_on:
      - zenohd
    ports:
      - "8080:8080/tcp"
      - "14560:14560/udp"
      - "5760:5760/tcp"
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/api/v1/health"]
      interval: 10s
      timeout: 3s
      start_period: 5s
      retries: 3
    restart: unless-stopped
