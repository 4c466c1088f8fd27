# One image for the client, the scheduler and the workers, so all run the same versions: the
# runtime part of uv.lock, installed exactly (with its hashes) by uv, as `make demo` does.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1 UV_NO_CACHE=1 UV_PYTHON_DOWNLOADS=never \
    UV_PROJECT_ENVIRONMENT=/opt/cascade
WORKDIR /app
RUN pip install "uv==0.13.15"
COPY pyproject.toml uv.lock README.md ./
COPY pipeline ./pipeline
# --frozen: fail rather than re-resolve if uv.lock and pyproject.toml disagree; no extras (tests
# and docs stay out of the image); --no-editable: the package is copied into the environment.
RUN uv sync --frozen --no-editable --python /usr/local/bin/python3
ENV PATH=/opt/cascade/bin:$PATH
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
