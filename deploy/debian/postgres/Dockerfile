# PostgreSQL 15 from Debian bookworm, for machines without a container registry (scripts/debian_images.sh).
# Takes the official image's POSTGRES_DB / POSTGRES_USER / POSTGRES_PASSWORD and keeps its data in
# /var/lib/postgresql/data, so the same compose file and volume fit both.
ARG BASE_IMAGE=aclpress-debian:bookworm
FROM ${BASE_IMAGE}
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends postgresql-15 \
    && rm -rf /var/lib/apt/lists/* \
    && install -d -m 700 -o postgres -g postgres /var/lib/postgresql/data
COPY entrypoint.sh /usr/local/bin/entrypoint.sh
ENV PATH=/usr/lib/postgresql/15/bin:$PATH PGDATA=/var/lib/postgresql/data
USER postgres
ENTRYPOINT ["/usr/local/bin/entrypoint.sh"]
