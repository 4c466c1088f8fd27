# TLS for every connection of the stack: an override of docker-compose.yml.
#   .venv/bin/cascade tls-certs certs                 (a CA and scheduler/worker/client certs)
#   sudo chown -R 10001:10001 certs                   (the image's user must read the keys)
#   docker compose -f docker-compose.yml -f docker-compose.tls.yml up
# The scheduler then accepts only parties holding a certificate signed by certs/ca.pem.
# tests/test_tls.py runs these commands as real processes on 127.0.0.1.
version: "3.8"
services:
  scheduler:
    command: ["dask", "scheduler", "--protocol", "tls", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787", "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/scheduler.pem", "--tls-key", "/certs/scheduler-key.pem"]
    volumes:
      - ./certs:/certs:ro
  worker:
    command: ["dask", "worker", "tls://scheduler:8786", "--nthreads", "1", "--memory-limit", "4GB", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/worker.pem", "--tls-key", "/certs/worker-key.pem"]
    volumes:
      - ./certs:/certs:ro
  run:
    command: ["sh", "-c", "cascade run ${SWEEP:-sweeps/quickstart.toml} --store /data/results --scheduler tls://scheduler:8786 --tls-ca-file /certs/ca.pem --tls-cert /certs/client.pem --tls-key /certs/client-key.pem"]
    volumes:
      - ./certs:/certs:ro
