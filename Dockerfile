# podokin: one image for the API (`serve`) and for workers (`worker`).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src src
COPY migrations migrations
COPY benches benches
RUN cargo build --release --locked --bin podokin

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/podokin podokin && mkdir -p /var/lib/podokin && chown podokin /var/lib/podokin
COPY --from=build /src/target/release/podokin /usr/local/bin/podokin
COPY static /usr/share/podokin/static
ENV PODOKIN_STATIC_DIR=/usr/share/podokin/static
USER podokin
WORKDIR /var/lib/podokin
EXPOSE 8080
ENTRYPOINT ["podokin"]
CMD ["serve", "--bind", "0.0.0.0:8080"]
