# Production-like stack: web (gunicorn), Celery workers and beat, PostgreSQL, Redis, and an
# S3-compatible object store (MinIO) for uploads. Start it with
#   SECRET_KEY=... docker compose up -d --scale worker=2
# Where no container registry is reachable, build every image from Debian's packages instead:
#   scripts/debian_images.sh, then add  -f deploy/compose.debian.yml  (docs/deployment.md).
# Order: db, redis and objects healthy -> migrate and buckets done -> web, worker, beat.
x-build: &build
  context: .
  args:
    # Where no registry is reachable: ACLPRESS_BASE_IMAGE=aclpress-debian:bookworm (scripts/debian_images.sh).
    BASE_IMAGE: ${ACLPRESS_BASE_IMAGE:-python:3.11.11-slim-bookworm}

x-app: &app
  image: aclpress-app:latest
  build: *build
  # A worker's main process can exit when Redis restarts under it (a reconnect race in kombu's ack of a
  # message whose connection just closed): the supervisor starts it again, and its trials are recovered
  # by redelivery and the sweeper (docs/deployment.md). The same for web and beat.
  restart: unless-stopped
  environment: &env
    SECRET_KEY: ${SECRET_KEY:?set SECRET_KEY}
    ALLOWED_HOSTS: ${ALLOWED_HOSTS:-localhost,127.0.0.1}
    DATABASE_URL: postgres://aclpress:${POSTGRES_PASSWORD:-aclpress}@db:5432/aclpress
    CELERY_BROKER_URL: redis://redis:6379/0
    AWS_STORAGE_BUCKET_NAME: aclpress
    AWS_S3_ENDPOINT_URL: http://objects:9000
    AWS_S3_REGION_NAME: us-east-1
    AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-aclpress}
    AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:-aclpress-secret}
    # Put a TLS proxy (setting X-Forwarded-Proto and X-Forwarded-For) in front and set 1 for both:
    # secure cookies, HSTS, HTTPS redirect, and the lock-out keyed on the client's own address.
    ACLPRESS_HTTPS: ${ACLPRESS_HTTPS:-0}
    ACLPRESS_TRUSTED_PROXIES: ${ACLPRESS_TRUSTED_PROXIES:-0}
  depends_on: &ready
    db: {condition: service_healthy}
    redis: {condition: service_healthy}
    migrate: {condition: service_completed_successfully}
    buckets: {condition: service_completed_successfully}

x-job: &job
  image: aclpress-app:latest
  build: *build
  restart: "no"
  environment: *env

services:
  migrate:
    <<: *job
    command: python manage.py migrate --noinput
    depends_on:
      db: {condition: service_healthy}
  buckets:
    <<: *job
    command: python manage.py create_bucket
    depends_on:
      objects: {condition: service_healthy}
      migrate: {condition: service_completed_successfully}
  web:
    <<: *app
    command: gunicorn aclpress_web.wsgi --bind 0.0.0.0:8000 --workers 3 --timeout 120
    # Only this machine's loopback: the TLS proxy in front is what clients reach.
    ports: ["127.0.0.1:${ACLPRESS_HTTP_PORT:-8000}:8000"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=5)"]
      interval: 10s
      timeout: 10s
      retries: 6
      start_period: 20s
  worker:
    <<: *app
    command: celery -A aclpress_web worker --loglevel info --concurrency 2
    healthcheck:
      test: ["CMD-SHELL", "celery -A aclpress_web inspect ping --timeout 10 -d celery@$$HOSTNAME"]
      interval: 30s
      timeout: 30s
      retries: 3
      start_period: 60s
  beat:
    <<: *app
    # Beat writes its schedule after every task it sends (CELERY_BEAT_SYNC_EVERY): a file older than
    # two minutes means it stopped sending the sweeps.
    command: celery -A aclpress_web beat --loglevel info --schedule /tmp/celerybeat-schedule
    healthcheck:
      test: ["CMD-SHELL", "find /tmp -maxdepth 1 -name 'celerybeat-schedule*' -mmin -2 | grep -q ."]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 60s
  db:
    image: postgres:16.6-bookworm
    environment:
      POSTGRES_DB: aclpress
      POSTGRES_USER: aclpress
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-aclpress}
    restart: unless-stopped
    volumes: [db:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -U aclpress"]
      interval: 5s
      retries: 20
  redis:
    image: redis:7.4.1-bookworm
    command: redis-server --appendonly yes
    restart: unless-stopped
    volumes: [redis:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 20
  objects:
    image: minio/minio:RELEASE.2024-12-18T13-15-44Z
    command: server /data --console-address :9001
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-aclpress}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-aclpress-secret}
    restart: unless-stopped
    volumes: [objects:/data]
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      retries: 20

volumes:
  db:
  redis:
  objects:
