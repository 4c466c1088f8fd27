"""TLS for scheduler connections: the client's certificates for a ``tls://`` scheduler, the SLURM
backend's certificates (configured, else temporary), and a probe telling a user which scheme a
scheduler speaks. The certificates themselves: :mod:`pipeline.sweep.cluster.certificates`.
"""

from __future__ import annotations

import socket
import ssl
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.sweep.cluster_settings import ClusterError, ClusterSettings, setting

if TYPE_CHECKING:
    from distributed.security import Security


def client_security(settings: ClusterSettings, address: str | None) -> Security | None:
    """The client's :class:`~distributed.security.Security` for ``address``, or ``None``.

    ``tls://`` needs a CA, a certificate and a key; ``distributed.comm.require-encryption``
    refuses a plain address. The files are checked here so that a typo is one line, not a
    handshake traceback.
    """
    import dask
    from distributed.security import Security

    require = bool(dask.config.get("distributed.comm.require-encryption", False))
    scheme = address.split("://", 1)[0] if address and "://" in address else "tcp"
    if scheme != "tls":
        if require:
            raise ClusterError(
                f"{address}: Dask config distributed.comm.require-encryption is set; "
                "use a tls:// address with --tls-ca-file, --tls-cert and --tls-key"
            )
        return None
    files = _tls_files(settings, str(address))
    ca, cert, key = files
    return Security(
        tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True
    )


_TLS_SETTINGS = ("tls_ca_file", "tls_cert", "tls_key")


def _tls_files(settings: ClusterSettings, what: str) -> tuple[str, str, str]:
    ca, cert, key = (getattr(settings, name) for name in _TLS_SETTINGS)
    given = dict(zip(_TLS_SETTINGS, (ca, cert, key), strict=True))
    missing = [str(setting(name).flag) for name, value in given.items() if not value]
    if missing:
        raise ClusterError(
            f"{what}: TLS needs a CA, a certificate and a key; missing {', '.join(missing)} "
            "(or [cluster] tls_ca_file/tls_cert/tls_key, or Dask config distributed.comm.tls.*)"
        )
    for name, path in given.items():
        if not Path(str(path)).is_file():
            source = settings.sources.get(name, str(setting(name).flag))
            raise ClusterError(f"{source}: no such file {path}")
    return str(ca), str(cert), str(key)


def slurm_security(settings: ClusterSettings) -> Security:
    """TLS for the SLURM backend: the configured certificate for every role, else temporary
    certificates (dask-jobqueue writes the worker's copy to the shared temporary directory)."""
    from distributed.security import Security

    if settings.tls_ca_file or settings.tls_cert or settings.tls_key:
        ca, cert, key = _tls_files(settings, "--cluster slurm")
        return Security(
            tls_ca_file=ca,
            tls_scheduler_cert=cert,
            tls_scheduler_key=key,
            tls_worker_cert=cert,
            tls_worker_key=key,
            tls_client_cert=cert,
            tls_client_key=key,
            require_encryption=True,
        )
    return Security.temporary()


def speaks_tls(address: str, timeout: float = 5.0) -> bool:
    """Whether the server at ``tcp://HOST:PORT`` completes a TLS handshake (certificate not
    verified: this only tells a user which scheme to use)."""
    host, port = _host_port(address)
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    try:
        with (
            socket.create_connection((host, port), timeout=timeout) as raw,
            ctx.wrap_socket(raw, server_hostname=host) as tls,
        ):
            return tls.version() is not None
    except (OSError, ssl.SSLError):
        # A TLS server that wants a client certificate may still reject us after the hello;
        # an SSLError other than a plain-text reply means TLS was spoken.
        return False


def _host_port(address: str) -> tuple[str, int]:
    rest = address.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    return host.strip("[]"), int(port)
