# oda in a container: one image for every role (router, learner, depthsvc, actor).
# UNTESTED: Docker could not run on the machine where this was written (no daemon).
#   docker build -f deploy/Dockerfile -t oda .        (from the repository root)
#   docker run --rm oda --help
FROM python:3.11-slim

# PyBullet's TinyRenderer needs no GPU or X server; libgl is not required.
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 oda
WORKDIR /opt/oda
COPY pyproject.toml README.md ./
COPY common ./common
COPY actors ./actors
COPY learner ./learner
COPY depthsvc ./depthsvc

# The CPU build of torch first (no multi-GB CUDA download); a GPU host can pass
# --build-arg TORCH_INDEX=https://download.pytorch.org/whl/cu124 instead.
ARG TORCH=torch==2.13.0
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN pip install --no-cache-dir --index-url ${TORCH_INDEX} ${TORCH} \
    && pip install --no-cache-dir . \
    && apt-get purge -y build-essential && apt-get autoremove -y

USER oda
# Certificates, users.txt and the JSON5 configs are mounted at /etc/oda (read-only);
# checkpoints at /var/lib/oda.
VOLUME ["/etc/oda", "/var/lib/oda"]
WORKDIR /var/lib/oda
EXPOSE 7447
ENTRYPOINT ["oda"]
CMD ["--help"]
