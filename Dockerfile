# The magtensor server image: one static-ish binary on Debian bookworm, run as uid 10001.
#
#   podman build --format docker -t magtensor .      (or: docker build -t magtensor .)
#   podman run --rm -p 8080:8080 magtensor
#
# Both base images are build arguments, pinned to the official images by default. Where no
# registry answers, scripts/container.sh makes equivalent images locally (debootstrap for
# Debian, the host's Rust toolchain for the build stage) and passes them here.
ARG BUILD_IMAGE=docker.io/library/rust:1.95-slim-bookworm
ARG RUNTIME_IMAGE=docker.io/library/debian:bookworm-slim

FROM ${BUILD_IMAGE} AS build
WORKDIR /src
# jemalloc (the server's allocator) is built from source: it needs make (gcc comes with the image).
RUN apt-get update && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*
COPY Cargo.toml Cargo.lock build.rs ./
COPY proto proto
COPY src src
COPY benches benches
# The OpenAPI document embeds the example bodies (src/http/openapi.rs).
COPY examples examples
# The registry and the target directory are cache mounts that outlive the build: after a
# source change only magtensor itself is compiled again, not its ~300 dependencies.
RUN --mount=type=cache,id=magtensor-cargo-registry,target=/usr/local/cargo/registry \
    --mount=type=cache,id=magtensor-target,target=/src/target \
    cargo build --release --locked --bin magtensor \
    && cp target/release/magtensor /usr/local/bin/magtensor

FROM ${RUNTIME_IMAGE}
ARG VERSION=0.1.0
LABEL org.opencontainers.image.title="magtensor" \
      org.opencontainers.image.description="Magnetic tensor gradiometer service: simulate, localize, calibrate" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0"
RUN useradd --system --uid 10001 --user-group --no-create-home --shell /usr/sbin/nologin magtensor
COPY --from=build /usr/local/bin/magtensor /usr/local/bin/magtensor
USER 10001:10001
ENV MAGTENSOR_LISTEN=0.0.0.0:8080 \
    MAGTENSOR_LOG_FORMAT=json
EXPOSE 8080
# `magtensor health` asks /healthz of MAGTENSOR_LISTEN: the image needs no curl.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
    CMD ["/usr/local/bin/magtensor", "health", "--timeout", "2"]
ENTRYPOINT ["/usr/local/bin/magtensor"]
CMD ["serve"]
