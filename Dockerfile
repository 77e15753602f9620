# Path-planning service: one uvicorn process + a worker pool sized to the container's CPUs.
# Build: docker build -t pathplanner .   Run: docker run -p 8000:8000 pathplanner

# -- build stage: install the project and its dependencies into a venv --------------------
FROM python:3.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
RUN python -m venv /opt/venv
COPY pyproject.toml README.md ./
COPY planners ./planners
COPY schemas ./schemas
COPY service ./service
RUN /opt/venv/bin/pip install --no-cache-dir . \
    && find /opt/venv -name "__pycache__" -type d -prune -exec rm -rf {} +

# -- runtime stage: the venv only, a numeric non-root user ---------------------------------
FROM python:3.11-slim-bookworm
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/var/cache/numba \
    PLANNER_HOST=0.0.0.0 \
    PLANNER_PORT=8000 \
    PLANNER_DB=/var/lib/pathplanner/jobs.sqlite3
COPY --from=build /opt/venv /opt/venv
# Compile the numba kernels at build time so a container starts warm.
RUN mkdir -p /var/cache/numba /var/lib/pathplanner \
    && python -c "from planners.runner import warm_up; warm_up()" \
    && chown -R 10001:10001 /var/cache/numba /var/lib/pathplanner
WORKDIR /var/lib/pathplanner
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('PLANNER_PORT', '8000') + '/livez', timeout=4)"]
CMD ["python", "-m", "service"]
