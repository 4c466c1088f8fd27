# Scheduler + workers + a one-shot `run` service, all from the project's image.
#   docker compose up --scale worker=4          (then the run service submits the sweep)
#   SWEEP=sweeps/paper-inner.toml docker compose up
# TLS variant (certificates made with `cascade tls-certs certs`; docs/security.md):
#   docker compose -f docker-compose.yml -f docker-compose.tls.yml up
# Workers write their own regions of the run store, so they and `run` mount the same volume;
# the scheduler never touches results and mounts nothing.
# Ports are published on 127.0.0.1 of the host only: a Dask scheduler runs whatever a client
# sends it. CASCADE_PUBLISH=0.0.0.0 opens them to the network (use the TLS variant then).
# Inside the stack the scheduler listens on the container's own interfaces (0.0.0.0 there is
# the container's network namespace), so workers on the compose network can reach it.
version: "3.8"
services:
  scheduler:
    build: .
    image: cascade-pipeline:latest
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    ports:
      - "${CASCADE_PUBLISH:-127.0.0.1}:8786:8786"
      - "${CASCADE_PUBLISH:-127.0.0.1}:8787:8787"
  worker:
    image: cascade-pipeline:latest
    depends_on:
      - scheduler
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "1", "--memory-limit", "4GB", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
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
