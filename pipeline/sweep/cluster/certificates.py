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
from collections.abc import Sequence
from pathlib import Path

ROLES = ("scheduler", "worker", "client")
CA_FILE = "ca.pem"
CA_KEY_FILE = "ca-key.pem"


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
    tools other than Dask that check them.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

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
