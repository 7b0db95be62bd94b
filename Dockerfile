# One image for every radrv service; docker-compose.yml picks the service by its command.
# BASE: any image with Python >= 3.11 and its venv module, e.g. the Debian one that
# scripts/podman_compose.py makes where no registry can be reached (docs/containers.md).
ARG BASE=python:3.11-slim
FROM ${BASE}

WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
# A venv: a Debian system python's pip refuses to install (PEP 668) and may be called pip3.
RUN python3 -m venv /opt/radrv && /opt/radrv/bin/pip install --no-cache-dir . \
    && useradd --create-home --uid 1000 radrv \
    && mkdir -p /home/radrv/.cache/radrv && chown -R radrv /home/radrv/.cache
# (the verifier's artifact cache: a volume mounted there starts with this owner)
ENV PATH=/opt/radrv/bin:$PATH
USER radrv
ENTRYPOINT ["radrv"]
CMD ["--help"]
