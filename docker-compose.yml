# The production stack as an agency would deploy it: the API, workers, PostgreSQL with
# PostGIS and Redis. (Written for Docker Compose v2; Docker does not run on the machine
# where pavetrace was developed, so this file has not been run there.)
#
#   docker compose up -d --build        # then: curl localhost:8000/healthz
#   docker compose up -d --scale worker=4
#
# The image is built from the checked-out source by the inline Dockerfile below (the
# repository's top level holds no Dockerfile of its own).

x-pavetrace: &pavetrace
  image: pavetrace:latest
  build:
    context: .
    dockerfile_inline: |
      FROM python:3.11-slim
      WORKDIR /src
      COPY pyproject.toml README.md ./
      COPY app ./app
      COPY workers ./workers
      COPY migrations ./migrations
      RUN pip install --no-cache-dir . && useradd --system pavetrace
      USER pavetrace
  environment:
    PAVETRACE_ENVIRONMENT: production
    PAVETRACE_DATABASE_URL: postgresql+psycopg://pavetrace:${POSTGRES_PASSWORD:-pavetrace}@db:5432/pavetrace
    PAVETRACE_BROKER_URL: redis://redis:6379/0
    PAVETRACE_MAX_BBOX_AREA_KM2: "5000"
  depends_on:
    db:
      condition: service_healthy
    redis:
      condition: service_healthy
  restart: unless-stopped

services:
  db:
    image: postgis/postgis:15-3.4
    environment:
      POSTGRES_DB: pavetrace
      POSTGRES_USER: pavetrace
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-pavetrace}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pavetrace -d pavetrace"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  migrate:
    <<: *pavetrace
    command: ["pavetrace", "migrate"]
    restart: "no"

  api:
    <<: *pavetrace
    command: ["pavetrace", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 30
      start_period: 60s

  worker:
    <<: *pavetrace
    command: ["pavetrace", "worker", "--concurrency", "2"]
    depends_on:
      migrate:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD-SHELL", "celery -A workers.celery_app:celery_app inspect ping -d celery@$$HOSTNAME --timeout 5 || exit 1"]
      interval: 30s
      timeout: 15s
      retries: 5
      start_period: 60s

volumes:
  pgdata:
  redisdata:
