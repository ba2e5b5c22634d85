# Build: docker build -t magtensor .
# Run:   docker run --rm -p 8080:8080 magtensor
FROM rust:1.88-slim-bookworm AS build
WORKDIR /src
# jemalloc (the server's allocator) is built from source: it needs make.
RUN apt-get update && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*
COPY Cargo.toml Cargo.lock build.rs ./
COPY proto proto
COPY src src
COPY benches benches
# The OpenAPI document embeds the example bodies (src/http/openapi.rs).
COPY examples examples
RUN cargo build --release --locked --bin magtensor

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --no-create-home magtensor
COPY --from=build /src/target/release/magtensor /usr/local/bin/magtensor
USER 10001
ENV MAGTENSOR_LISTEN=0.0.0.0:8080 \
    MAGTENSOR_LOG_FORMAT=json
EXPOSE 8080
ENTRYPOINT ["/usr/local/bin/magtensor"]
CMD ["serve"]
