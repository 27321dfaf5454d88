# The station server in a container, installed from its own Debian package:
# the build stage compiles and packages it (cpack), the runtime stage
# installs that .deb on debian:bookworm-slim (no compilers) and runs it as
# the package's `station` user (docs/deploy.md).
#   docker build -t station .
#   docker run -p 8080:8080 -v station-data:/var/lib/station station
FROM debian:bookworm AS build
WORKDIR /src
# The dependencies first: this layer is rebuilt only when the list changes.
COPY scripts/install-deps scripts/install-deps
RUN scripts/install-deps --runtime && rm -rf /var/lib/apt/lists/*
COPY . .
# Without -Werror: an image build is not the place to fail on a new warning.
RUN cmake -S . -B build/docker -G Ninja -DCMAKE_BUILD_TYPE=Release -DSTATION_WERROR=OFF \
      -DSTATION_BUILD_TESTS=OFF -DSTATION_BUILD_BENCH=OFF \
 && cmake --build build/docker -j"$(nproc)" --target station-server \
 && cd build/docker && cpack -G DEB -D CPACK_COMPONENTS_ALL=server

FROM debian:bookworm-slim
COPY --from=build /src/build/docker/packages/ /tmp/packages/
# apt resolves the package's Depends (its shared libraries) from Debian; the
# postinst creates the station user and /var/lib/station.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      /tmp/packages/station-server_*.deb \
 && rm -rf /var/lib/apt/lists/* /tmp/packages
USER station
WORKDIR /var/lib/station
VOLUME /var/lib/station
EXPOSE 8080
# --bind 0.0.0.0 so the published port reaches the server inside the
# container; off loopback the server serves only TLS (docs/server.md, "Trust
# model"): --tls auto keeps a self-signed certificate in the volume.
CMD ["/usr/bin/station-server", "--data", "/var/lib/station", "--bind", "0.0.0.0", "--port", "8080", "--tls", "auto"]
