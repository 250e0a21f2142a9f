# Build from crates.io alone; migrations are embedded at compile time.
FROM rust:1-bookworm AS builder
WORKDIR /src
COPY Cargo.toml Cargo.lock build.rs ./
COPY src ./src
COPY migrations ./migrations
COPY assets ./assets
RUN cargo build --release --locked --bin fibernet

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --home /data fibernet \
    && mkdir -p /data && chown fibernet /data
COPY --from=builder /src/target/release/fibernet /usr/local/bin/fibernet
USER fibernet
WORKDIR /data
ENV FIBERNET_ADDR=0.0.0.0:8080 \
    FIBERNET_DATABASE_URL=sqlite:///data/fibernet.db \
    FIBERNET_LOG_FORMAT=json
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
# exec form: SIGTERM reaches fibernet, which requeues running jobs and exits.
ENTRYPOINT ["fibernet"]
CMD ["serve"]
