# One image for every seasnake process (router, learner, replay, actors); compose picks the command.
#
# Conventional route (a machine that reaches Docker Hub and PyTorch's CPU wheel index):
#   docker build -f deploy/Dockerfile -t seasnake:latest .
# Offline route (`make image` picks it when Docker Hub is unreachable): a base made from Debian's
# packages with debootstrap, and a wheelhouse that pip filled on the host (deploy/wheelhouse/):
#   docker build -f deploy/Dockerfile --build-arg BASE_IMAGE=seasnake-base:bookworm \
#     --build-arg WHEELS=wheelhouse -t seasnake:latest .
# Nothing is downloaded over HTTPS inside the build on the offline route (apt uses plain HTTP).
ARG BASE_IMAGE=python:3.11-slim

# --- runtime: the base with a Python 3.11 interpreter (Debian's, when the base has none) -------
FROM ${BASE_IMAGE} AS runtime
RUN if ! command -v python3 >/dev/null 2>&1; then \
        apt-get update \
        && apt-get install -y --no-install-recommends python3 python3-venv \
        && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb; \
    fi

# --- build: the project and its dependencies into /opt/venv (wheels only: no compiler) --------
FROM runtime AS build
# index: PyTorch's CPU index for torch, PyPI for the rest; wheelhouse: only deploy/wheelhouse/
ARG WHEELS=index
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
COPY deploy/wheelhouse /wheels
RUN python3 -m venv /opt/venv
WORKDIR /src
# The dependencies first, in a layer that only pyproject.toml invalidates (code changes rebuild
# in seconds); the project itself after, without dependencies. Removed after: torch's C++
# headers (no extension is built here) and PyBullet's example models (the project builds its own).
COPY pyproject.toml ./
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN set -e; \
    python3 -c 'import tomllib; \
        print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' \
        > requirements.txt; \
    echo 'setuptools>=68' >> requirements.txt; \
    case "$WHEELS" in \
      wheelhouse) /opt/venv/bin/pip install --no-index --find-links /wheels --only-binary=:all: \
                    -r requirements.txt ;; \
      index) /opt/venv/bin/pip install --index-url "$TORCH_INDEX" torch==2.13.0 \
             && /opt/venv/bin/pip install --only-binary=:all: -r requirements.txt ;; \
      *) echo "WHEELS must be index or wheelhouse, not $WHEELS" >&2; exit 2 ;; \
    esac; \
    rm -rf /opt/venv/lib/python3.11/site-packages/torch/include \
        /opt/venv/lib/python3.11/site-packages/pybullet_data
COPY setup.py README.md ./
COPY package ./package
COPY common ./common
COPY services ./services
COPY cli ./cli
COPY deploy/__init__.py deploy/compose.yaml deploy/Dockerfile ./deploy/
COPY deploy/presets ./deploy/presets
COPY deploy/trials ./deploy/trials
# (pip leaves every module byte-compiled: a container's processes start without compiling)
RUN /opt/venv/bin/pip install --no-deps --no-build-isolation . \
    && /opt/venv/bin/pip uninstall -y pip setuptools wheel >/dev/null 2>&1; \
    /opt/venv/bin/python -m compileall -q /opt/venv/lib/python3.11/site-packages/seasnake

# --- final: the interpreter, the virtualenv, nothing else -------------------------------------
FROM runtime
COPY --from=build /opt/venv /opt/venv
# The shipped trial database at a fixed path (compose's replay service ingests it from here).
# A fixed uid/gid 10001: the credentials compose mounts are made readable by that group
# (deploy/credentials.sh); /claims is where actor replicas claim their identities.
RUN mkdir -p /opt/seasnake \
    && ln -s /opt/venv/lib/python3.11/site-packages/seasnake/deploy/trials /opt/seasnake/trials \
    && test -s /opt/seasnake/trials/hardware-trials.mcap \
    && groupadd --system --gid 10001 seasnake \
    && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/seasnake seasnake \
    && mkdir -p /data/checkpoints /data/replay /claims && chown -R seasnake:seasnake /data /claims
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    SEASNAKE_ZENOH_CONNECT=tcp/router:7447
USER seasnake
WORKDIR /home/seasnake
CMD ["seasnake", "--help"]
