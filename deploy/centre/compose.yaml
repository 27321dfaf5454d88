# A training centre in containers: one PostgreSQL holding every station's
# record, and two stations writing to it (docs/scaling.md, "Running a
# centre"). Each station is the repository's Dockerfile; in a real centre
# each runs on its own machine beside its cameras, with the same
# --database URL.
#   cp env.example .env   # then set STATION_DB_PASSWORD
#   docker compose up -d --build
#   docker compose exec bay-1 station-server user add ann --data /var/lib/station
#   docker compose exec db pg_dump -U station -Fc station > station-$(date +%F).dump
name: station-centre

services:
  db:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: station
      POSTGRES_DB: station
      POSTGRES_PASSWORD: ${STATION_DB_PASSWORD:?set STATION_DB_PASSWORD in .env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "station", "-d", "station"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  bay-1: &station
    build:
      context: ../..
    image: station
    depends_on:
      db:
        condition: service_healthy
    environment:
      # The stations read the URL from the environment, so the password is
      # not on a command line (ps) nor in the image.
      STATION_DATABASE: postgresql://station:${STATION_DB_PASSWORD}@db:5432/station
    command: ["/usr/bin/station-server", "--data", "/var/lib/station", "--bind", "0.0.0.0",
              "--port", "8080", "--station-name", "bay-1", "--retention-days", "365"]
    ports: ["8081:8080"]
    volumes:
      - bay1:/var/lib/station
    restart: unless-stopped

  bay-2:
    <<: *station
    command: ["/usr/bin/station-server", "--data", "/var/lib/station", "--bind", "0.0.0.0",
              "--port", "8080", "--station-name", "bay-2", "--retention-days", "365"]
    ports: ["8082:8080"]
    volumes:
      - bay2:/var/lib/station

volumes:
  pgdata:
  bay1:
  bay2:
