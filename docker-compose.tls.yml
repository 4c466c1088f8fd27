# TLS for every connection of the stack: an override of docker-compose.yml.
#   .venv/bin/cascade tls-certs certs                 (a CA and scheduler/worker/client certs)
#   sudo chown -R 10001:10001 certs                   (the image's user must read the keys)
#   docker compose -f docker-compose.yml -f docker-compose.tls.yml up
# The scheduler then accepts only parties holding a certificate signed by certs/ca.pem; any of
# them can submit code (Dask has no roles), see docs/security.md. Each service mounts only its
# own certificate and key and the CA's certificate, never the CA's key (certs/ca-key.pem makes
# new certificates: keep it off the machines that run the stack). The scheduler's dashboard is
# served over HTTPS with the scheduler's certificate (it has no login: keep its port private).
# tests/e2e/test_tls.py runs these commands as real processes on 127.0.0.1.
version: "3.8"
services:
  scheduler:
    command: ["dask", "scheduler", "--protocol", "tls", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787", "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/scheduler.pem", "--tls-key", "/certs/scheduler-key.pem"]
    environment:
      DASK_DISTRIBUTED__SCHEDULER__DASHBOARD__TLS__CERT: /certs/scheduler.pem
      DASK_DISTRIBUTED__SCHEDULER__DASHBOARD__TLS__KEY: /certs/scheduler-key.pem
    volumes:
      - ./certs/ca.pem:/certs/ca.pem:ro
      - ./certs/scheduler.pem:/certs/scheduler.pem:ro
      - ./certs/scheduler-key.pem:/certs/scheduler-key.pem:ro
  worker:
    command: ["dask", "worker", "tls://scheduler:8786", "--nthreads", "1", "--memory-limit", "4GB", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--tls-ca-file", "/certs/ca.pem", "--tls-cert", "/certs/worker.pem", "--tls-key", "/certs/worker-key.pem"]
    volumes:
      - ./certs/ca.pem:/certs/ca.pem:ro
      - ./certs/worker.pem:/certs/worker.pem:ro
      - ./certs/worker-key.pem:/certs/worker-key.pem:ro
  run:
    command: ["sh", "-c", "cascade run ${SWEEP:-sweeps/quickstart.toml} --store /data/results --scheduler tls://scheduler:8786 --tls-ca-file /certs/ca.pem --tls-cert /certs/client.pem --tls-key /certs/client-key.pem"]
    volumes:
      - ./certs/ca.pem:/certs/ca.pem:ro
      - ./certs/client.pem:/certs/client.pem:ro
      - ./certs/client-key.pem:/certs/client-key.pem:ro
