# PostgreSQL, Redis and the S3 server built from Debian's own packages on the base that
# scripts/debian_images.sh imports (no container registry needed); the app's image takes the same
# base through ACLPRESS_BASE_IMAGE:
#   ACLPRESS_BASE_IMAGE=aclpress-debian:bookworm docker compose -f docker-compose.yml -f deploy/compose.debian.yml up -d
# PostgreSQL 15 and Redis 7 from Debian; moto's S3 server in place of MinIO (it keeps objects in
# memory: for tests, not for patient data).
x-base: &base
  args:
    BASE_IMAGE: ${ACLPRESS_DEBIAN_IMAGE:-aclpress-debian:bookworm}

services:
  db:
    image: aclpress-postgres:15
    build:
      context: deploy/debian/postgres
      <<: *base
  redis:
    image: aclpress-redis:7
    build:
      context: deploy/debian/redis
      <<: *base
    command: redis-server --bind 0.0.0.0 --protected-mode no --dir /data --appendonly yes
  objects:
    image: aclpress-s3:moto
    build:
      context: deploy
      dockerfile: debian/s3/Dockerfile
      <<: *base
    command: /opt/moto/bin/moto_server -H 0.0.0.0 -p 9000
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9000/', timeout=5)"]
