# One image for the api and worker services (docker-compose.yml).
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libopenblas0 procps && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
RUN python -m pip install --no-cache-dir -c requirements.lock -e .
ENV ACLDSS_DATA_DIR=/data NUMBA_CACHE_DIR=/data/numba
VOLUME /data
