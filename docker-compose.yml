services:
  fibernet:
    build: .
    ports:
      - "8080:8080"
    environment:
      FIBERNET_ADDR: 0.0.0.0:8080
      FIBERNET_DATABASE_URL: sqlite:///data/fibernet.db
      FIBERNET_LOG_FORMAT: json
      # FIBERNET_WORKERS: "4"
      # FIBERNET_JOB_TIME_LIMIT: "3600"
    volumes:
      - fibernet-data:/data
    # Time for running jobs to be returned to the queue on `docker compose down`.
    stop_grace_period: 15s
    restart: unless-stopped

volumes:
  fibernet-data:
