#!/usr/bin/env bash
# A Docker engine for `make compose-test`: Debian's docker.io (and docker-compose, debootstrap) when
# missing, and dockerd started when none answers. Needs root, as installing packages does.
set -euo pipefail
if ! command -v dockerd > /dev/null || ! command -v debootstrap > /dev/null \
   || ! { docker compose version > /dev/null 2>&1 || command -v docker-compose > /dev/null; }; then
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q docker.io docker-compose debootstrap > /dev/null
fi
if ! docker info > /dev/null 2>&1; then
  nohup dockerd > /var/log/aclpress-dockerd.log 2>&1 &
  for _ in $(seq 60); do docker info > /dev/null 2>&1 && break; sleep 1; done
  docker info > /dev/null 2>&1 || { echo "dockerd did not start; see /var/log/aclpress-dockerd.log" >&2; exit 1; }
fi
echo "docker engine: $(docker version --format '{{.Server.Version}}')"
