# The armada release binary in a small runtime image. Build from the repository root:
#   docker build -f deploy/k8s/Dockerfile -t armada:latest .
FROM rust:1.90-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked && strip target/release/armada

FROM debian:bookworm-slim
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates \
    && rm -rf /var/lib/apt/lists/* && useradd --uid 10001 --create-home armada
COPY --from=build /src/target/release/armada /usr/local/bin/armada
USER 10001
# The mTLS configuration names its files relative to the working directory
# (certs/ca.pem, …): the certificate Secret is mounted at /certs.
WORKDIR /
ENTRYPOINT ["/usr/local/bin/armada"]
