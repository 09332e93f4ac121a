# The service with a PostgreSQL database shared by a lab's rigs:
#   docker compose -f docker/compose.yaml up --build
# The dashboard URL with the operator's token is printed in the lumenforce container's log.
services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: lumenforce
      POSTGRES_PASSWORD: lumenforce
      POSTGRES_DB: lumenforce
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U lumenforce -d lumenforce"]
      interval: 2s
      timeout: 3s
      retries: 30
  lumenforce:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      LUMENFORCE_SERVER__DATABASE_URL: '"postgresql+psycopg://lumenforce:lumenforce@db:5432/lumenforce"'
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - data:/data
    depends_on:
      db:
        condition: service_healthy
volumes:
  pgdata:
  data:
