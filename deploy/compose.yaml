# cgahand on several replicas: the image twice, Redis (sessions), PostgreSQL (catalog)
# and nginx in front, routing by session id.
#
#   docker compose -f deploy/compose.yaml up --build
#   curl localhost:8000/readyz
#
# Set CGAHAND_DB_PASSWORD (and CGAHAND_API_KEY) in the environment or an .env file
# beside this file; README.md, "Several replicas", says what each part does and what
# happens when it fails.
name: cgahand

x-replica: &replica
  build:
    context: ..
    dockerfile: Dockerfile
  image: cgahand:latest
  environment:
    CGAHAND_REDIS_URL: redis://redis:6379/0
    CGAHAND_DATABASE_URL: postgresql://cgahand:${CGAHAND_DB_PASSWORD:-cgahand}@postgres:5432/cgahand
    # sessions in Redis run in the API process; scale with more replicas
    CGAHAND_ENGINE_WORKERS: "0"
    CGAHAND_BULK_WORKERS: "1"
    CGAHAND_API_KEY: ${CGAHAND_API_KEY:-}
    CGAHAND_MAX_SESSIONS: "1000"
    CGAHAND_SESSION_TTL_S: "600"
  depends_on:
    redis:
      condition: service_healthy
    postgres:
      condition: service_healthy
  restart: unless-stopped

services:
  api-1: *replica
  api-2: *replica

  redis:
    image: redis:7
    # the append-only file, fsynced every second: a restart keeps the sessions
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: cgahand
      POSTGRES_PASSWORD: ${CGAHAND_DB_PASSWORD:-cgahand}
      POSTGRES_DB: cgahand
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "cgahand", "-d", "cgahand"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  nginx:
    image: nginx:1.27
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
    ports:
      - "8000:8000"
    depends_on:
      - api-1
      - api-2
    restart: unless-stopped

volumes:
  redis-data:
  postgres-data:
