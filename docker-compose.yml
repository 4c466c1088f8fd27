# Scheduler + workers + a one-shot `run` service, all from the project's image.
#   docker compose up --scale worker=4          (then the run service submits the sweep)
#   SWEEP=sweeps/paper-inner.toml docker compose up
# Workers write their own regions of the run store, so every service mounts the same volume.
version: "3.8"
services:
  scheduler:
    build: .
    image: cascade-pipeline:latest
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    ports:
      - "8786:8786"
      - "8787:8787"
    volumes:
      - results:/data
  worker:
    image: cascade-pipeline:latest
    depends_on:
      - scheduler
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "1", "--memory-limit", "4GB"]
    volumes:
      - results:/data
    deploy:
      replicas: 2
  run:
    image: cascade-pipeline:latest
    depends_on:
      - scheduler
      - worker
    command: ["sh", "-c", "cascade run ${SWEEP:-sweeps/quickstart.toml} --store /data/results --scheduler tcp://scheduler:8786"]
    volumes:
      - results:/data
    restart: "no"
volumes:
  results:
