# syntax=docker/dockerfile:1
# The kinevo image: the `kinevo` binary on a slim Debian, running as an unprivileged user.
#   docker build -f deploy/Dockerfile -t kinevo:latest .
# It runs `kinevo master …` or `kinevo worker …` (see deploy/k8s).

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
# Cache mounts keep the registry and the build folder between builds (BuildKit).
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin kinevo \
 && cp target/release/kinevo /usr/local/bin/kinevo \
 && strip /usr/local/bin/kinevo

FROM debian:bookworm-slim
RUN useradd --uid 10001 --create-home --home-dir /data kinevo
COPY --from=build /usr/local/bin/kinevo /usr/local/bin/kinevo
USER kinevo
WORKDIR /data
# gRPC (WorkQueue, Monitor, health, reflection) and Prometheus metrics.
EXPOSE 50051 9090
ENTRYPOINT ["kinevo"]
CMD ["--help"]
