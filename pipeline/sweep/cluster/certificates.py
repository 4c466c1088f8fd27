"""A private CA and one certificate per Dask role for `tls://` schedulers (`cascade tls-certs`).

Dask's TLS (``distributed.comm.tls``) verifies that each side's certificate is signed by the CA
given to it; it does not check host names. So one CA signs a certificate for the scheduler, one
for the workers and one for clients, and a party without a certificate from this CA is refused.
The CA key stays with whoever makes certificates; keys are written readable by their owner only.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from collections.abc import Sequence
from pathlib import Path

ROLES = ("scheduler", "worker", "client")
CA_FILE = "ca.pem"
CA_KEY_FILE = "ca-key.pem"
#: Validity accepted, in days: at least one (0 would issue certificates that have already
#: expired), at most 100 years (X.509 dates end in 9999; Python's in year 9999 too).
MIN_DAYS = 1
MAX_DAYS = 36500
_DNS_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?\Z", re.ASCII)
DNS_NAME_MAX_LENGTH = 253  # RFC 1035, written without the trailing dot


class CertificateRequestError(ValueError):
    """A validity or a subjectAltName that no certificate is made for; ``option`` is the
    ``cascade tls-certs`` flag it came from."""

    def __init__(self, option: str, reason: str) -> None:
        super().__init__(f"{option}: {reason}")
        self.option = option
        self.reason = reason


def check_days(days: object) -> int:
    """A validity in days, :data:`MIN_DAYS` .. :data:`MAX_DAYS`."""
    if isinstance(days, bool) or not isinstance(days, int) or not MIN_DAYS <= days <= MAX_DAYS:
        raise CertificateRequestError(
            "--days", f"must be a whole number of days from {MIN_DAYS} to {MAX_DAYS}, got {days!r}"
        )
    return days


def check_hostname(host: str) -> str:
    """An IP address or a DNS host name (RFC 1123 labels, ASCII; IDNA for other scripts)."""
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        pass
    shown = repr(host) if len(host) <= 80 else repr(host[:77] + "...")
    if not host.isascii():
        try:
            hint = f"; write it as IDNA: {host.encode('idna').decode('ascii')}"
        except UnicodeError:
            hint = ""
        raise CertificateRequestError(
            "--hostnames", f"{shown} is not ASCII: a DNS name in a certificate is ASCII{hint}"
        )
    name = host[:-1] if host.endswith(".") else host
    if len(name) > DNS_NAME_MAX_LENGTH:
        raise CertificateRequestError(
            "--hostnames",
            f"{shown} is {len(name)} characters; a DNS name is at most {DNS_NAME_MAX_LENGTH}",
        )
    labels = name.split(".")
    for label in labels:
        if len(label) > 63:
            raise CertificateRequestError(
                "--hostnames", f"{shown} has a label of {len(label)} characters; at most 63"
            )
        if not _DNS_LABEL.match(label):
            raise CertificateRequestError(
                "--hostnames",
                f"{shown} is neither an IP address nor a DNS name (labels of letters, digits "
                "and inner hyphens, separated by dots)",
            )
    if labels[-1].isdigit():
        # 999.1.1.1: a DNS name's top-level label is never all digits, so this is a mistyped
        # IPv4 address, which a client would never match
        raise CertificateRequestError(
            "--hostnames", f"{shown} is not a valid IP address, and not a DNS name"
        )
    return name


def check_hostnames(hostnames: Sequence[str]) -> list[str]:
    """The subjectAltNames, each checked; at least one."""
    hosts = [check_hostname(h.strip()) for h in hostnames if h.strip()]
    if not hosts:
        raise CertificateRequestError(
            "--hostnames", "no host name given (comma-separated DNS names or IP addresses)"
        )
    return hosts


def certificate_files(directory: str | os.PathLike[str]) -> dict[str, Path]:
    """``{"ca": .., "ca_key": .., "scheduler": .., "scheduler_key": .., ...}`` under directory."""
    d = Path(directory)
    out = {"ca": d / CA_FILE, "ca_key": d / CA_KEY_FILE}
    for role in ROLES:
        out[role] = d / f"{role}.pem"
        out[f"{role}_key"] = d / f"{role}-key.pem"
    return out


def write_certificates(
    directory: str | os.PathLike[str],
    hostnames: Sequence[str] = ("localhost", "127.0.0.1"),
    days: int = 365,
) -> dict[str, Path]:
    """Create the CA and the three role certificates (EC P-256) in ``directory``.

    Raises ``FileExistsError`` naming the first file that exists: nothing is overwritten.
    ``hostnames`` (DNS names or IP addresses) go into each certificate's subjectAltName, for
    tools other than Dask that check them. Every input is checked before any file is written
    (:class:`CertificateRequestError`), so a refused request leaves nothing to refuse a re-run.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    days = check_days(days)
    hostnames = check_hostnames(hostnames)
    files = certificate_files(directory)
    for path in files.values():
        if path.exists():
            raise FileExistsError(f"{path} exists; refusing to overwrite certificates")
    Path(directory).mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    until = now + datetime.timedelta(days=days)
    sans: list[x509.GeneralName] = []
    for h in hostnames:
        try:
            sans.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            sans.append(x509.DNSName(h))

    def name(common: str) -> x509.Name:
        return x509.Name(
            [
                x509.NameAttribute(NameOID.ORGANIZATION_NAME, "cascade-pipeline"),
                x509.NameAttribute(NameOID.COMMON_NAME, common),
            ]
        )

    def write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
        data = key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)

    def write_cert(path: Path, cert: x509.Certificate) -> None:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        with os.fdopen(fd, "wb") as fh:
            fh.write(cert.public_bytes(serialization.Encoding.PEM))

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name("cascade-pipeline CA")
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    write_key(files["ca_key"], ca_key)
    write_cert(files["ca"], ca_cert)
    for role in ROLES:
        key = ec.generate_private_key(ec.SECP256R1())
        # Every Dask party is both a TLS server and a TLS client (workers listen, and dial
        # the scheduler and each other), so each certificate allows both uses.
        cert = (
            x509.CertificateBuilder()
            .subject_name(name(f"cascade {role}"))
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(until)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(x509.SubjectAlternativeName(sans), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        write_key(files[f"{role}_key"], key)
        write_cert(files[role], cert)
    return files
