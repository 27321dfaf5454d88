# The station server in a container: same install script and build as the
# README's commands. docker build -t station . && docker run -p 8080:8080 station
FROM debian:12
WORKDIR /opt/station
COPY . .
RUN scripts/install-deps --runtime \
 && cmake --preset release -DSTATION_BUILD_TESTS=OFF -DSTATION_BUILD_BENCH=OFF -DSTATION_WERROR=OFF \
 && cmake --build --preset release -j"$(nproc)" \
 && cmake --install build/release --prefix /usr/local \
 && rm -rf build /var/lib/apt/lists/*
EXPOSE 8080
VOLUME /opt/station/station-data
# --bind 0.0.0.0 so the published port reaches the server inside the container.
CMD ["station-server", "--bind", "0.0.0.0", "--port", "8080", "--data", "/opt/station/station-data"]
