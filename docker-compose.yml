# podokin at scale: one Postgres, the API (with no in-process workers), and
# workers that scale out: `docker compose up --scale worker=4`.
# The database is the coordinator: workers claim jobs with leases from the
# same Postgres (FOR UPDATE SKIP LOCKED), on one machine or many.
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: podokin
      POSTGRES_PASSWORD: podokin
      POSTGRES_DB: podokin
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U podokin -d podokin"]
      interval: 2s
      timeout: 3s
      retries: 30

  api:
    build: .
    command: ["serve", "--bind", "0.0.0.0:8080", "--workers", "0"]
    environment:
      DATABASE_URL: postgres://podokin:podokin@postgres:5432/podokin
      RUST_LOG: info
    ports:
      - "8080:8080"
    depends_on:
      postgres:
        condition: service_healthy

  worker:
    build: .
    command: ["worker"]
    environment:
      DATABASE_URL: postgres://podokin:podokin@postgres:5432/podokin
      PODOKIN_WORKERS: "1"
      RUST_LOG: info
    depends_on:
      postgres:
        condition: service_healthy
    deploy:
      replicas: 1

volumes:
  pgdata:
