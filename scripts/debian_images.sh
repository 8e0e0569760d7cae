#!/usr/bin/env bash
# Build every image of the stack from Debian's own packages, for machines that reach no container
# registry: a bookworm base made by debootstrap and imported into Docker (once; kept as the image
# aclpress-debian:bookworm), then the app, PostgreSQL, Redis and S3 images on it.
#
#   scripts/debian_images.sh            # then: ACLPRESS_BASE_IMAGE=aclpress-debian:bookworm \
#                                       #   docker compose -f docker-compose.yml -f deploy/compose.debian.yml up -d
#
# ACLPRESS_CA_BUNDLE: a PEM bundle to trust while building (a TLS-inspecting proxy's CA); it is
# copied into deploy/ca/ (git-ignored). COMPOSE: the compose command (docker compose, or docker-compose).
set -euo pipefail
cd "$(dirname "$0")/.."
BASE=${ACLPRESS_DEBIAN_IMAGE:-aclpress-debian:bookworm}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
COMPOSE=${COMPOSE:-$(docker compose version > /dev/null 2>&1 && echo "docker compose" || echo docker-compose)}

if ! docker image inspect "$BASE" > /dev/null 2>&1; then
  command -v debootstrap > /dev/null || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap; }
  root=$(mktemp -d)
  trap 'rm -rf "$root"' EXIT
  start=$(date +%s)
  debootstrap --variant=minbase bookworm "$root" "$MIRROR" > /dev/null
  tar -C "$root" -c . | docker import - "$BASE" > /dev/null
  echo "debian base $BASE: made in $(( $(date +%s) - start )) s"
fi

if [ -n "${ACLPRESS_CA_BUNDLE:-}" ]; then
  cp "$ACLPRESS_CA_BUNDLE" deploy/ca/extra-ca-bundle.crt
fi

start=$(date +%s)
ACLPRESS_BASE_IMAGE=$BASE ACLPRESS_DEBIAN_IMAGE=$BASE SECRET_KEY=${SECRET_KEY:-build-only} \
  $COMPOSE -f docker-compose.yml -f deploy/compose.debian.yml build --quiet
echo "images built in $(( $(date +%s) - start )) s"
