# The MuJoCo Fetch actor (Python) with the pins of actor/requirements.txt. Build context:
# the repo root. deploy/build-images.sh downloads the wheels on the host into
# target/docker/wheels/ and passes OFFLINE=1 (containers here cannot reach PyPI); with
# OFFLINE=0 and an empty wheels folder, pip installs from PyPI.
# python3-venv is in the runtime stage too, so that both stages share one apt-get layer
# (one package-list download on a cold cache), at the cost of a few MB in the image.
FROM debian:bookworm-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/*

# The venv and the gRPC stubs are made here; the wheels, and the build tools' venv that
# generates the stubs (grpcio-tools, a build dependency only), stay behind in this stage.
FROM runtime AS build
ARG OFFLINE=0
COPY actor/requirements.txt actor/requirements-build.txt /app/actor/
COPY target/docker/wheels/ /tmp/wheels/
RUN python3 -m venv /opt/ker \
 && python3 -m venv /tmp/build \
 && if [ "$OFFLINE" = 1 ]; then index=--no-index; else index=; fi \
 && /opt/ker/bin/pip install --no-cache-dir --disable-pip-version-check $index --find-links /tmp/wheels -r /app/actor/requirements.txt \
 && /tmp/build/bin/pip install --no-cache-dir --disable-pip-version-check $index --find-links /tmp/wheels -r /app/actor/requirements-build.txt \
 && /opt/ker/bin/python -m pip uninstall --yes --quiet pip
COPY proto/ker /app/proto/ker
COPY actor/build_proto.py /app/actor/build_proto.py
COPY actor/ker_actor /app/actor/ker_actor
RUN /tmp/build/bin/python /app/actor/build_proto.py

FROM runtime
COPY --from=build /opt/ker /opt/ker
COPY --from=build /app /app
RUN groupadd --system --gid 10001 ker \
 && useradd --system --uid 10001 --gid ker --home-dir /app --no-create-home ker \
 && install -d -o ker -g ker /tmp/iceoryx2
ENV PYTHONPATH=/app/actor PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1
WORKDIR /app
USER ker
ENTRYPOINT ["/opt/ker/bin/python", "-m", "ker_actor.cli"]
