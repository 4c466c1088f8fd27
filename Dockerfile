# One image for the client, the scheduler and the workers, so all run the same versions.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY pipeline ./pipeline
RUN pip install --upgrade pip && pip install .
COPY sweeps ./sweeps
# Every process runs as an unprivileged user; it owns only the data directory. Results and the
# catalog live on a volume shared by the workers and the run service (see docker-compose.yml).
RUN groupadd --gid 10001 cascade \
    && useradd --uid 10001 --gid cascade --home-dir /data --no-create-home --shell /usr/sbin/nologin cascade \
    && mkdir -p /data/results /data/catalog \
    && chown -R cascade:cascade /data
ENV CASCADE_CATALOG=/data/catalog NUMBA_CACHE_DIR=/tmp/numba-cache
USER cascade
CMD ["cascade", "--help"]
