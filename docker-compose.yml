# Production-like stack: web (gunicorn), Celery workers and beat, PostgreSQL, Redis, and an
# S3-compatible object store (MinIO) for uploads. Scale workers with
#   docker compose up -d --scale worker=4
# or run more workers on other machines pointed at the same DATABASE_URL and CELERY_BROKER_URL.
x-app: &app
  build: .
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
    AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-aclpress}
    AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:-aclpress-secret}
    ACLPRESS_VAR_DIR: /tmp/aclpress
    # Put a TLS proxy (setting X-Forwarded-Proto) in front and set 1: secure cookies, HSTS, HTTPS redirect.
    ACLPRESS_HTTPS: ${ACLPRESS_HTTPS:-0}
  depends_on:
    db: {condition: service_healthy}
    redis: {condition: service_started}
    objects: {condition: service_started}

services:
  web:
    <<: *app
    command: sh -c "python manage.py migrate --noinput && gunicorn aclpress_web.wsgi --bind 0.0.0.0:8000 --workers 3 --timeout 120"
    ports: ["8000:8000"]
  worker:
    <<: *app
    command: celery -A aclpress_web worker --loglevel info --concurrency 2
  beat:
    <<: *app
    command: celery -A aclpress_web beat --loglevel info --schedule /tmp/celerybeat-schedule
  db:
    image: postgres:16
    environment:
      POSTGRES_DB: aclpress
      POSTGRES_USER: aclpress
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-aclpress}
    volumes: [db:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U aclpress"]
      interval: 5s
      retries: 20
  redis:
    image: redis:7
    command: redis-server --appendonly yes
    restart: unless-stopped
    volumes: [redis:/data]
  objects:
    image: minio/minio
    command: server /data --console-address :9001
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-aclpress}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-aclpress-secret}
    volumes: [objects:/data]
  buckets:
    image: minio/mc
    depends_on: [objects]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-aclpress}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-aclpress-secret}
    entrypoint: >
      sh -c "until mc alias set local http://objects:9000 $${MINIO_ROOT_USER:-aclpress} $${MINIO_ROOT_PASSWORD:-aclpress-secret}; do sleep 1; done;
             mc mb --ignore-existing local/aclpress"

volumes:
  db:
  redis:
  objects:
