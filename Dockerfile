# One image for web, worker, beat and the one-shot jobs (docker-compose.yml picks the command).
#
# BASE_IMAGE: any Debian bookworm image. The default is the official Python image; where no container
# registry is reachable, scripts/debian_images.sh makes a bookworm base from Debian's own packages,
# and Python comes from Debian (3.11 in bookworm).
ARG BASE_IMAGE=python:3.11.11-slim-bookworm

FROM ${BASE_IMAGE} AS base
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates libglib2.0-0 \
       $(command -v python3 > /dev/null || echo python3 python3-venv) \
    && rm -rf /var/lib/apt/lists/*
# Optional extra CA certificates (a hospital's TLS-inspecting proxy): *.crt files in deploy/ca/ are
# added to the system bundle, which pip is told to use.
COPY deploy/ca/ /usr/local/share/ca-certificates/aclpress/
RUN update-ca-certificates > /dev/null
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python3 -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH

# The BlazePose ONNX models, converted from the mediapipe wheel as `make models` does
# (scripts/build_models.py writes them with their checksums in manifest.json).
FROM base AS models
COPY requirements-models.txt scripts/build_models.py /build/
RUN python3 -m venv /build/venv && /build/venv/bin/pip install --quiet -r /build/requirements-models.txt
RUN /build/venv/bin/pip download --quiet --no-deps mediapipe==0.10.14 --python-version 3.11 \
       --platform manylinux2014_x86_64 --only-binary=:all: -d /build/wheels \
    && /build/venv/bin/python /build/build_models.py /build/wheels/mediapipe-0.10.14-*.whl /build/models

FROM base
WORKDIR /app
COPY requirements.txt .
RUN pip install --quiet -r requirements.txt
COPY . .
COPY --from=models /build/models/ /app/build/models/
# Static files are collected here at build time; ACLPRESS_VAR_DIR (run-time state) is elsewhere.
ENV ACLPRESS_STATIC_ROOT=/app/static ACLPRESS_VAR_DIR=/var/lib/aclpress
RUN SECRET_KEY=build-only python manage.py collectstatic --noinput > /dev/null \
    && useradd --create-home aclpress && mkdir -p /var/lib/aclpress && chown -R aclpress /var/lib/aclpress
USER aclpress
EXPOSE 8000
CMD ["gunicorn", "aclpress_web.wsgi", "--bind", "0.0.0.0:8000", "--workers", "3", "--timeout", "120"]
