# One image for the client, the scheduler and the workers, so all run the same versions.
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY pipeline ./pipeline
RUN pip install --upgrade pip && pip install .
COPY sweeps ./sweeps
# Results and the catalog live on a volume shared by every service (see docker-compose.yml).
RUN mkdir -p /data/results /data/catalog
ENV CASCADE_CATALOG=/data/catalog
CMD ["cascade", "--help"]
