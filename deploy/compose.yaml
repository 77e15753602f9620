# Scale-out topology: two API replicas behind a proxy, one PostgreSQL job store, a Dask
# scheduler and two Dask workers. `docker compose -f deploy/compose.yaml up --build`, then
# http://127.0.0.1:8000/ (the proxy). See docs/scaling.md. The one-command start without any of
# this stays `scripts/serve` (local pool + SQLite).
name: pathplanner

x-planner: &planner
  build:
    context: ..
    dockerfile: Dockerfile
  image: pathplanner:latest
  restart: unless-stopped

x-api-env: &api-env
  PLANNER_BACKEND: dask
  PLANNER_DASK_SCHEDULER: tcp://scheduler:8786
  PLANNER_STORE: postgres
  PLANNER_POSTGRES_URL: postgresql://planner:planner@postgres:5432/planner
  PLANNER_LEASE_S: "15"
  PLANNER_WORKERS: "2"  # plans in flight per replica (the cluster's worker count)
  PLANNER_HOST: 0.0.0.0
  PLANNER_PORT: "8000"

services:
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: planner
      POSTGRES_PASSWORD: planner
      POSTGRES_DB: planner
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "planner"]
      interval: 5s
      retries: 10

  scheduler:
    <<: *planner
    command: ["python", "-m", "service.dask_cluster", "scheduler", "--host", "0.0.0.0"]
    healthcheck:
      disable: true

  worker-1:
    <<: *planner
    command: ["python", "-m", "service.dask_cluster", "worker", "tcp://scheduler:8786",
              "--nworkers", "1"]
    depends_on: [scheduler]
    healthcheck:
      disable: true

  worker-2:
    <<: *planner
    command: ["python", "-m", "service.dask_cluster", "worker", "tcp://scheduler:8786",
              "--nworkers", "1"]
    depends_on: [scheduler]
    healthcheck:
      disable: true

  api-1:
    <<: *planner
    environment:
      <<: *api-env
      PLANNER_REPLICA_ID: api-1
    depends_on:
      postgres: {condition: service_healthy}
      scheduler: {condition: service_started}

  api-2:
    <<: *planner
    environment:
      <<: *api-env
      PLANNER_REPLICA_ID: api-2
    depends_on:
      postgres: {condition: service_healthy}
      scheduler: {condition: service_started}

  proxy:
    image: nginx:1.27-bookworm
    volumes:
      - ./nginx.conf:/etc/nginx/conf.d/default.conf:ro
    ports:
      - "127.0.0.1:8000:8000"
    depends_on: [api-1, api-2]

volumes:
  pgdata:
