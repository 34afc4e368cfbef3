# One image for every fallin role: router, world, recorder and robot (and the tools: info, analyze, acl, ...).
#
#   docker build -f docker/Dockerfile -t fallin:local .                 # the build context is the repository root
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=fallin-base:bookworm -t fallin:local .
#   docker run --rm fallin:local scenarios    # ENTRYPOINT is `fallin`: the arguments are its subcommand
#
# docker/compose.yaml builds it once (the router service) and runs it (see the README's "Docker" section).
#
# BASE_IMAGE is any image that provides: Python >= 3.11 as `python` on PATH (the router's healthcheck runs it),
# a `pip` on PATH that may install (a venv first on PATH, not a PEP 668 "externally managed" system Python), CA
# certificates that let pip reach its index through this network, and `useradd`. python:3.11-slim does; where it
# cannot be pulled, .ci/docker_engine.py makes one with debootstrap.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Only what the package needs: pyproject.toml, the README it names as its readme, and the four packages
# (their data files, scenarios/*.toml, come along as package data). Every dependency, and the setuptools that
# builds the project, at the version docker/constraints.txt pins.
# The pinned dependencies are a layer of their own, so that a change to fallin's code rebuilds only the last one.
WORKDIR /src
COPY docker/constraints.txt /etc/fallin-constraints.txt
RUN pip install -r /etc/fallin-constraints.txt
COPY pyproject.toml README.md ./
COPY agents ./agents
COPY world ./world
COPY tools ./tools
COPY fallin ./fallin
# Then compile the world's numba kernels into their on-disk cache beside the installed modules (from /, so that
# it is the installed package that is imported; readable by every user), so that no container pays the first
# run's compile (seconds) before its first tick.
RUN PIP_CONSTRAINT=/etc/fallin-constraints.txt pip install . && cd / && rm -rf /src && python -m fallin.world.kernels

# A user without privileges runs every role. /data is where the recorder writes (compose mounts a volume there; a
# fresh named volume takes this directory's owner), /etc/fallin where zenoh configs are mounted read-only.
RUN useradd --uid 10001 --user-group --create-home --shell /usr/sbin/nologin fallin \
    && mkdir -p /data /etc/fallin \
    && chown fallin:fallin /data
USER fallin
WORKDIR /data

# The zenoh router's port (only the router listens; every other role connects to it).
EXPOSE 7447

ENTRYPOINT ["fallin"]
CMD ["--help"]
