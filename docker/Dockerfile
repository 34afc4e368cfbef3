# One image for every fallin role: router, world, recorder and robot (and the tools: info, analyze, acl, ...).
#
#   docker build -f docker/Dockerfile -t fallin .        # the build context is the repository root
#   docker run --rm fallin scenarios                     # ENTRYPOINT is `fallin`: the arguments are its subcommand
#
# docker/compose.yaml builds and runs it (see the README's "Docker" section).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Only what the package needs: pyproject.toml, the README it names as its readme, and the three packages
# (their data files, scenarios/*.toml, come along as package data).
WORKDIR /src
COPY pyproject.toml README.md ./
COPY agents ./agents
COPY world ./world
COPY tools ./tools
RUN pip install . && rm -rf /src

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
