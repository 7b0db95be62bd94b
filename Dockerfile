# One image for every radrv service; docker-compose.yml picks the service by its command.
FROM python:3.11-slim

WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
RUN pip install --no-cache-dir . && useradd --create-home --uid 1000 radrv \
    && mkdir -p /home/radrv/.cache/radrv && chown -R radrv /home/radrv/.cache
# (the verifier's artifact cache: a volume mounted there starts with this owner)
USER radrv
ENTRYPOINT ["radrv"]
CMD ["--help"]
