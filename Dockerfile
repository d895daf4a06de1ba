# One image for the api and worker services (docker-compose.yml).
# The first stage builds the wheel; the image installs it with the lock's pins and holds no
# source checkout, as any machine that installs acldss (tests/packaging/test_wheel.py does the same).
FROM python:3.11-slim AS wheel
WORKDIR /src
COPY requirements.lock ./
RUN python -m pip install --no-cache-dir -c requirements.lock build
COPY pyproject.toml README.md LICENSE NOTICE ./
# backend/acldss/data links to these three: the package data
COPY backend backend
COPY models models
COPY frontend frontend
COPY migrations migrations
# a developer's egg-info lists the files of their checkout: the wheel is built from these sources alone
RUN rm -rf backend/*.egg-info && python -m build --wheel --outdir /wheel

FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libopenblas0 procps && rm -rf /var/lib/apt/lists/*
COPY requirements.lock /tmp/requirements.lock
COPY --from=wheel /wheel /tmp/wheel
RUN python -m pip install --no-cache-dir -c /tmp/requirements.lock /tmp/wheel/*.whl && rm -rf /tmp/wheel /tmp/requirements.lock
# Not root: a flaw in the service or the engine gets an unprivileged user, who owns only /data.
RUN useradd --system --uid 10001 --home-dir /data acldss && mkdir -p /data && chown acldss /data && chmod 0700 /data
USER acldss
WORKDIR /data
ENV ACLDSS_DATA_DIR=/data NUMBA_CACHE_DIR=/data/numba
VOLUME /data
