# The distributed shape: API, Celery workers (scale with `docker compose up --scale worker=4`),
# PostgreSQL, Redis and an S3-compatible object store (MinIO) shared by every machine.
x-service-env: &service-env
  P3D_DATABASE_URL: postgresql+psycopg://p3d:p3d@postgres:5432/p3dtrack
  P3D_BROKER_URL: redis://redis:6379/0
  P3D_STORAGE_BACKEND: s3
  P3D_S3_ENDPOINT_URL: http://minio:9000
  P3D_S3_BUCKET: p3dtrack
  P3D_S3_ACCESS_KEY_ID: p3d
  P3D_S3_SECRET_ACCESS_KEY: p3d-secret-key
  P3D_DATA_DIR: /var/lib/p3dtrack

x-app: &app
  build: .
  image: p3dtrack:latest
  environment: *service-env
  restart: unless-stopped
  depends_on:
    migrate:
      condition: service_completed_successfully
    redis:
      condition: service_healthy
    minio:
      condition: service_started

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: p3d
      POSTGRES_PASSWORD: p3d
      POSTGRES_DB: p3dtrack
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U p3d -d p3dtrack"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  minio:
    image: minio/minio:latest
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: p3d
      MINIO_ROOT_PASSWORD: p3d-secret-key
    volumes:
      - minio:/data
    ports:
      - "9001:9001"

  migrate:
    build: .
    image: p3dtrack:latest
    environment: *service-env
    command: ["p3dtrack", "db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy

  api:
    <<: *app
    command: ["p3dtrack", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-migrate"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health/ready')"]
      interval: 10s
      timeout: 5s
      retries: 10

  worker:
    <<: *app
    command: ["p3dtrack", "worker", "--concurrency", "2"]
    deploy:
      replicas: 2

volumes:
  postgres:
  redis:
  minio:
