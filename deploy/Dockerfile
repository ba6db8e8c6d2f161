# syntax=docker/dockerfile:1
# The kinevo image: the `kinevo` binary on a slim Debian, running as an unprivileged user.
#   docker build -f deploy/Dockerfile -t kinevo:latest .
# It runs `kinevo master …` or `kinevo worker …` (see deploy/k8s).

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
# The image's code is built for x86-64-v3 (.cargo/config.toml). For nodes with older CPUs:
#   docker build --build-arg KINEVO_RUSTFLAGS="-C target-cpu=x86-64" …
# (an empty RUSTFLAGS would also drop the config's flags, hence a name of its own).
ARG KINEVO_RUSTFLAGS
# Cache mounts keep the registry and the build folder between builds (BuildKit).
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    ${KINEVO_RUSTFLAGS:+env RUSTFLAGS="$KINEVO_RUSTFLAGS"} cargo build --release --locked --bin kinevo \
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
