# Prometheus for the compose file, from Debian's own `prometheus` package: its server binary
# only (the package's web-console assets and their JavaScript dependencies are left out;
# the HTTP API and the built-in UI need none of them). Build context: the repo root, after
# deploy/build-images.sh has put the package in target/docker/debs/ (`apt-get download
# prometheus`, so that the build needs no network inside the image).
FROM debian:bookworm-slim
COPY target/docker/debs/prometheus.deb /tmp/prometheus.deb
RUN dpkg-deb --fsys-tarfile /tmp/prometheus.deb | tar -x -C / ./usr/bin/prometheus \
 && rm /tmp/prometheus.deb \
 && install -d -o nobody -g nogroup /prometheus
COPY deploy/prometheus/prometheus.yml /etc/prometheus/prometheus.yml
USER nobody
WORKDIR /prometheus
VOLUME /prometheus
EXPOSE 9090
ENTRYPOINT ["/usr/bin/prometheus"]
CMD ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus", "--web.listen-address=:9090"]
