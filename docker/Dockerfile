# The MULTI digital twin: one image for `twin serve`, `twin emulate` and every other
# `twin` command. Build from the repository root (the build context):
#
#     docker build -f docker/Dockerfile -t multi-twin:0.1.0 .
#     docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 multi-twin:0.1.0
#
# or start the whole system (router, emulator, twin) with docker/compose.yaml.

# ---- builder: the wheel, with config/ and web/ inside it (setup.py) --------------------
FROM python:3.11-slim AS builder

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /src
COPY pyproject.toml setup.py MANIFEST.in README.md ./
COPY twin ./twin
COPY config ./config
COPY web ./web
RUN pip wheel --no-deps --wheel-dir /wheels .

# ---- the image: the installed wheel, no checkout ---------------------------------------
FROM python:3.11-slim

# The eclipse-zenoh Python package, pinned to the release of the router image in
# docker/compose.yaml (tests/test_docker_files.py checks that the two agree).
ARG ZENOH_VERSION=1.10.1

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The package finds its config/ and web/ inside itself (twin/resources.py); /app is the
# working directory (the compose file's docker/bus.toml), /data holds recordings and
# parameter versions.
WORKDIR /app
RUN useradd --create-home --uid 1000 twin \
    && mkdir /data \
    && chown twin:twin /data /app
COPY --from=builder /wheels /tmp/wheels
RUN pip install /tmp/wheels/*.whl "eclipse-zenoh==${ZENOH_VERSION}" \
    && rm -rf /tmp/wheels
COPY --chown=twin:twin docker/bus.toml ./docker/bus.toml

USER twin
# Compile the model once now (numba caches it in ~/.cache/multi-twin/numba of the user
# twin): the emulator's 9-DOF plant and the live twin's 3-DOF stepper, so a container
# starts in seconds.
RUN python -c "from twin.live.bench import cars_per_core; cars_per_core(0.2)"

# [http] port and [viser] port of config/server.toml
EXPOSE 8000 8080
ENTRYPOINT ["twin"]
# alone, `docker run` gets the whole system in one container (the emulator embedded)
CMD ["serve", "--host", "0.0.0.0", "--viser-host", "0.0.0.0", "--data-dir", "/data"]
