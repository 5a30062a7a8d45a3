"""A private certificate authority and per-role certificates for Zenoh TLS / mutual TLS.

Zenoh's TLS link (rustls) needs PEM files: the CA certificate every node trusts, and for
each node a certificate plus a PKCS#8 private key. Every role certificate carries both
the serverAuth and clientAuth usages, because one process may listen (router, a peer)
and connect (client) with the same identity. The certificate's common name is the
identity that Zenoh access control matches (`cert_common_names`), so it is the role's
name: `router`, `learner`, `depthsvc`, or the actor's id.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

DEFAULT_HOSTS = ("localhost", "127.0.0.1")


@dataclass(frozen=True)
class CertPair:
    """Where one identity's PEM files are."""

    cert: Path
    """The PEM certificate (for the CA: the file every node trusts)."""
    key: Path
    """The PEM private key (PKCS#8), readable by its owner only."""


def _new_key() -> ec.EllipticCurvePrivateKey:
    # P-256 ECDSA: small, fast, and accepted by rustls (Zenoh's TLS stack).
    return ec.generate_private_key(ec.SECP256R1())


def _write_pair(
    out_dir: Path, name: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey
) -> CertPair:
    out_dir.mkdir(parents=True, exist_ok=True)
    cert_path, key_path = out_dir / f"{name}.pem", out_dir / f"{name}-key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_bytes = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    # Create the key file owner-only from the start, never world-readable for a moment.
    fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key_bytes)
    return CertPair(cert_path, key_path)


def _validity(days: int) -> tuple[dt.datetime, dt.datetime]:
    now = dt.datetime.now(dt.UTC)
    # Back-date by an hour so that a slightly late clock on another host still accepts it.
    return now - dt.timedelta(hours=1), now + dt.timedelta(days=days)


def make_ca(out_dir: Path, common_name: str = "oda-ca", days: int = 3650) -> CertPair:
    """Create a self-signed CA (`ca.pem`, `ca-key.pem`) in `out_dir`."""
    key = _new_key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    start, end = _validity(days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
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
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    return _write_pair(out_dir, "ca", cert, key)


def _subject_alt_names(hosts: tuple[str, ...]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def load_ca(ca: CertPair) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """Read a CA made by `make_ca` back from disk."""
    cert = x509.load_pem_x509_certificate(ca.cert.read_bytes())
    key = serialization.load_pem_private_key(ca.key.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{ca.key}: expected an EC private key")
    return cert, key


def make_role_cert(
    ca: CertPair,
    out_dir: Path,
    common_name: str,
    hosts: tuple[str, ...] = DEFAULT_HOSTS,
    days: int = 825,
) -> CertPair:
    """Issue `<common_name>.pem` / `<common_name>-key.pem`, signed by `ca`.

    `hosts` (DNS names or IP addresses) go in the subjectAltName: a client that verifies
    the name it connects to (Zenoh's `verify_name_on_connect`) needs the address it dials.
    """
    ca_cert, ca_key = load_ca(ca)
    key = _new_key()
    start, end = _validity(days)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(_subject_alt_names(hosts), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return _write_pair(out_dir, common_name, cert, key)


def make_site(
    out_dir: Path, names: list[str], hosts: tuple[str, ...] = DEFAULT_HOSTS
) -> dict[str, CertPair]:
    """A CA (reused when `out_dir` already holds one) and one certificate per name."""
    ca = CertPair(out_dir / "ca.pem", out_dir / "ca-key.pem")
    if not (ca.cert.exists() and ca.key.exists()):
        ca = make_ca(out_dir)
    pairs = {"ca": ca}
    for name in names:
        pairs[name] = make_role_cert(ca, out_dir, name, hosts)
    return pairs


def common_name_of(cert_path: Path) -> str:
    """The certificate's subject common name (what Zenoh ACL `cert_common_names` matches)."""
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)
