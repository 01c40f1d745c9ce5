# fcsim SITL image: `fcsim sitl` (physics + flight controller, MAVLink up) headless, as a non-root user.
#
#   docker build -f docker/Dockerfile -t fcsim .                      # from the repository root
#   docker build -f docker/Dockerfile --build-arg BASE=fcsim-base:bookworm -t fcsim .   # a local base image
#
# BASE: any Debian-like image with python3 (>= 3.11) and its venv module; the default is the official slim
# Python image. WHEELS + PIP_NO_INDEX=1: install only from a wheelhouse in the build context (offline builds).
# Configuration: the FCSIM_* environment variables (see README, "Docker") or `fcsim sitl` arguments after the
# image name. The MAVLink ports bind 0.0.0.0: give the vehicle a signing key where they are reachable, e.g.
# `-v $PWD/key:/run/fcsim/key:ro -e FCSIM_SIGNING_KEY=/run/fcsim/key` (owned by uid 10001, mode 600;
# docs/security.md).
ARG BASE=python:3.11-slim

FROM ${BASE} AS builder
ARG WHEELS=docker/wheels
ARG PIP_NO_INDEX=0
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_FIND_LINKS=/wheels \
    OPENBLAS_NUM_THREADS=1 \
    OMP_NUM_THREADS=1 \
    MPLBACKEND=Agg \
    NUMBA_CACHE_DIR=/opt/fcsim-cache/numba \
    FCSIM_STATE_DIR=/tmp/fcsim-state \
    PATH=/opt/fcsim/bin:$PATH
COPY ${WHEELS}/ /wheels/
COPY pyproject.toml README.md /src/
COPY fcsim /src/fcsim
COPY firmware_py /src/firmware_py
COPY gcs_scripts /src/gcs_scripts
# The runtime dependencies only (no test extras), from wheels: nothing is compiled.
RUN python3 -m venv /opt/fcsim \
    && pip install --no-cache-dir /src \
    && pip uninstall --yes pip setuptools
COPY docker/warm-cache.sh /usr/local/bin/fcsim-warm-cache
RUN fcsim-warm-cache
# Marks this stage's image, so that a test run can remove it afterwards (docker image prune --filter label=...).
ARG BUILD_ID=none
LABEL org.fcsim.build=${BUILD_ID}

FROM ${BASE}
ENV PATH=/opt/fcsim/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    OPENBLAS_NUM_THREADS=1 \
    OMP_NUM_THREADS=1 \
    MPLBACKEND=Agg \
    NUMBA_CACHE_DIR=/var/cache/fcsim/numba \
    FCSIM_STATE_DIR=/var/lib/fcsim \
    FCSIM_MAVLINK_BIND=0.0.0.0 \
    FCSIM_AFTER_FAILURE=wait
# The user fcsim, uid and gid 10001 (numeric, so the host can resolve it too).
RUN groupadd --system --gid 10001 fcsim \
    && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/fcsim --shell /usr/sbin/nologin fcsim \
    && install -d -o 10001 -g 10001 /var/lib/fcsim /var/cache/fcsim
COPY --from=builder /opt/fcsim /opt/fcsim
COPY --from=builder --chown=10001:10001 /opt/fcsim-cache/numba /var/cache/fcsim/numba
USER 10001:10001
WORKDIR /home/fcsim
# Instance 0's MAVLink ports (instance N: 18570 + N and 14580 + N); zenoh stays on the container's loopback.
EXPOSE 18570/udp 14580/udp
HEALTHCHECK --interval=5s --timeout=10s --start-period=60s --retries=2 \
    CMD ["fcsim", "health", "--timeout", "3"]
ENTRYPOINT ["fcsim", "sitl"]
