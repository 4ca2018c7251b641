# cgahand: one uvicorn process serving the REST/WebSocket API on port 8000.
#
#   docker build -t cgahand .
#   docker run -p 8000:8000 -v cgahand-data:/data cgahand
#
# BASE_IMAGE must provide python3 (3.11+) with the venv module; both stages use it,
# so the virtual environment built in the first runs unchanged in the second.
# scripts/docker-smoke.sh passes a locally bootstrapped Debian base when the registry
# cannot be reached.
ARG BASE_IMAGE=python:3.11-slim
# NODE_IMAGE builds the browser assets (/viewer, /docs, /redoc) from web/ in a stage of its own:
# node and node_modules stay there, only the built files reach the package.
ARG NODE_IMAGE=node:20-slim

FROM ${NODE_IMAGE} AS web
ARG NPM_CONFIG_REGISTRY
SHELL ["/bin/sh", "-eu", "-c"]
WORKDIR /src/web
COPY web/package.json web/package-lock.json ./
RUN npm ci --ignore-scripts --no-audit --no-fund
COPY web/build.mjs ./
COPY web/src ./src
RUN CGAHAND_WEB_OUT=/out npm run build

FROM ${BASE_IMAGE} AS build
# Optional, for builds behind a mirror or a TLS-inspecting proxy (unset: pip's defaults).
ARG PIP_INDEX_URL
ARG PIP_CERT
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
SHELL ["/bin/sh", "-eu", "-c"]
RUN python3 -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /src
COPY pyproject.toml README.md ./
COPY cga ./cga
COPY service ./service
COPY api ./api
# the built web assets, package data of api/ (api/webassets.py)
COPY --from=web /out ./api/static
# The project's wheel, then it with its run-time dependencies (pinned by the ranges in
# pyproject.toml) into the venv.
# The engine's compiled kernels are cached in NUMBA_CACHE_DIR: compiled here once, so
# that the container starts without compiling.
ENV NUMBA_CACHE_DIR=/var/cache/cgahand/numba
# With the scale extra (redis, psycopg): the same image runs one replica on SQLite or
# several on Redis and PostgreSQL (deploy/compose.yaml). The wheel's own file is
# installed, its dependencies pinned by pyproject.toml's ranges (DL3013 sees a name).
# hadolint ignore=DL3013
RUN pip wheel --no-deps --wheel-dir /wheels . \
 && set -- /wheels/cgahand-*.whl \
 && pip install "$1[scale]" \
 && python -I -c "import api.main, cga; from service.warmup import warm_up; warm_up()"

FROM ${BASE_IMAGE} AS runtime
LABEL org.opencontainers.image.title="cgahand" \
      org.opencontainers.image.description="Frame-by-frame grasp/pinch/hold validation of a tracked virtual hand" \
      org.opencontainers.image.licenses="MIT"
SHELL ["/bin/sh", "-eu", "-c"]
RUN groupadd --system --gid 10001 cgahand \
 && useradd --system --uid 10001 --gid cgahand --home-dir /nonexistent \
            --no-create-home --shell /usr/sbin/nologin cgahand \
 && mkdir -p /data \
 && chown cgahand:cgahand /data
COPY --from=build /opt/venv /opt/venv
COPY --from=build --chown=10001:10001 /var/cache/cgahand /var/cache/cgahand
ENV PATH=/opt/venv/bin:$PATH \
    NUMBA_CACHE_DIR=/var/cache/cgahand/numba \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    CGAHAND_HOST=0.0.0.0 \
    CGAHAND_PORT=8000 \
    CGAHAND_DATA_DIR=/data
VOLUME ["/data"]
WORKDIR /data
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; port = os.environ.get('CGAHAND_PORT', '8000'); sys.exit(0 if urllib.request.urlopen(f'http://127.0.0.1:{port}/healthz', timeout=4).status == 200 else 1)"]
CMD ["cgahand", "serve"]
