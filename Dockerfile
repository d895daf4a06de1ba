# One image for the api and worker services (docker-compose.yml).
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libopenblas0 procps && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN python -m pip install --no-cache-dir -c requirements.lock -e .
# Not root: a flaw in the service or the engine gets an unprivileged user, who owns only /data.
RUN useradd --system --uid 10001 --home-dir /data acldss && mkdir -p /data && chown acldss /data && chmod 0700 /data
USER acldss
ENV ACLDSS_DATA_DIR=/data NUMBA_CACHE_DIR=/data/numba
VOLUME /data
