"""Credentials for the bus: one certificate authority, one certificate per process.

Every process of a secure session (router, learner, replay, each actor, readers) authenticates
to the router with mutual TLS. Its *identity* is its certificate's common name; the router's
access control (``common/access_policy.py``) grants each identity exactly what its role needs.

On disk a credentials *root* holds one folder per identity, each self-contained so it can be
handed to one process (a ``--credentials DIR``, ``SEASNAKE_CREDENTIALS``, a compose secret)::

    <root>/ca/ca.pem, ca-key.pem        the authority (its key stays here: never hand it out)
    <root>/<identity>/ca.pem            the authority's certificate (to verify the router)
    <root>/<identity>/cert.pem          the identity's certificate (CN = identity)
    <root>/<identity>/key.pem           its private key (mode 0600)
    <root>/router/identities.json       who exists and with which role: the router's ACL input

Keys are ECDSA P-256 (fast to make: a session's worth takes milliseconds), certificates X.509 v3
made in-process with ``cryptography``.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

Role = Literal["router", "learner", "replay", "actor", "reader", "operator"]
ROLES: tuple[str, ...] = ("router", "learner", "replay", "actor", "reader", "operator")
MANIFEST = "identities.json"
MANIFEST_FORMAT = "seasnake-identities"
# An identity is one Zenoh key chunk (it appears in keys such as learner/gradients/<id>).
IDENTITY_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-.]{0,62}$")
DEFAULT_ROUTER_HOSTS = ("localhost", "router", "127.0.0.1", "::1")


class CredentialsError(ValueError):
    """Credentials that are missing, malformed or do not fit (the message says which file)."""


@dataclass(frozen=True)
class Identity:
    """One process's credentials folder."""

    directory: Path

    @property
    def ca(self) -> Path:
        return self.directory / "ca.pem"

    @property
    def cert(self) -> Path:
        return self.directory / "cert.pem"

    @property
    def key(self) -> Path:
        return self.directory / "key.pem"

    @property
    def name(self) -> str:
        """The certificate's common name: the identity the router's ACL knows."""
        return common_name(self.cert)


def check_identity_name(name: str) -> str:
    if not IDENTITY_PATTERN.match(name):
        raise CredentialsError(
            f"identity {name!r}: use 1-63 letters, digits, '-', '_' or '.' (it becomes a key chunk)"
        )
    return name


def common_name(cert_path: Path) -> str:
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    except (OSError, ValueError) as exc:
        raise CredentialsError(f"cannot read certificate {cert_path}: {exc}") from None
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not names:
        raise CredentialsError(f"certificate {cert_path} has no common name")
    return str(names[0].value)


def load_identity(directory: Path | str) -> Identity:
    """The identity in ``directory``; raises :class:`CredentialsError` naming what is missing."""
    identity = Identity(Path(directory).expanduser().resolve())
    if not identity.directory.is_dir():
        raise CredentialsError(f"no credentials folder at {identity.directory}")
    for path in (identity.ca, identity.cert, identity.key):
        if not path.is_file():
            raise CredentialsError(
                f"{path} is missing: a credentials folder holds ca.pem, cert.pem and key.pem "
                "(made by `seasnake certs` or by `seasnake up` under <run-dir>/credentials)"
            )
    identity.name  # noqa: B018 - fails early on a certificate that does not parse
    return identity


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "seasnake"),
            x509.NameAttribute(NameOID.COMMON_NAME, cn),
        ]
    )


def _write_private(path: Path, data: bytes) -> None:
    """Write a secret: created 0600 (never readable by others, even for a moment)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _san(hosts: list[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


@dataclass
class Authority:
    """A certificate authority that signs identities."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @classmethod
    def create(cls, days: float, label: str = "seasnake-ca") -> Authority:
        key = ec.generate_private_key(ec.SECP256R1())
        now = dt.datetime.now(dt.UTC)
        name = _name(label)
        cert = (
            x509.CertificateBuilder()
            .subject_name(name)
            .issuer_name(name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=False,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=True,
                    crl_sign=True,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
            .sign(key, hashes.SHA256())
        )
        return cls(key, cert)

    @classmethod
    def load(cls, root: Path) -> Authority:
        ca_dir = root / "ca"
        try:
            key = serialization.load_pem_private_key((ca_dir / "ca-key.pem").read_bytes(), None)
            cert = x509.load_pem_x509_certificate((ca_dir / "ca.pem").read_bytes())
        except (OSError, ValueError) as exc:
            raise CredentialsError(f"cannot load the authority in {ca_dir}: {exc}") from None
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise CredentialsError(f"{ca_dir / 'ca-key.pem'} is not an EC key")
        return cls(key, cert)

    def save(self, root: Path) -> None:
        ca_dir = root / "ca"
        ca_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        _write_private(ca_dir / "ca-key.pem", _key_pem(self.key))
        (ca_dir / "ca.pem").write_bytes(self.cert.public_bytes(serialization.Encoding.PEM))

    def issue(self, root: Path, name: str, days: float, hosts: list[str] | None = None) -> Identity:
        """Write ``<root>/<name>/{ca,cert,key}.pem``: a certificate with CN ``name``, valid for
        TLS client authentication and (with ``hosts``, for the router) server authentication."""
        check_identity_name(name)
        key = ec.generate_private_key(ec.SECP256R1())
        now = dt.datetime.now(dt.UTC)
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
        if hosts:
            usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
        builder = (
            x509.CertificateBuilder()
            .subject_name(_name(name))
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .add_extension(_san(list(hosts or [name])), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(self.key.public_key()), False
            )
        )
        cert = builder.sign(self.key, hashes.SHA256())
        directory = root / name
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
        _write_private(directory / "key.pem", _key_pem(key))
        (directory / "cert.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        (directory / "ca.pem").write_bytes(self.cert.public_bytes(serialization.Encoding.PEM))
        return Identity(directory)


@dataclass(frozen=True)
class Manifest:
    """Who may connect and with which role (the router builds its ACL from it)."""

    identities: dict[str, str]  # identity -> role

    def of_role(self, role: str) -> list[str]:
        return sorted(name for name, r in self.identities.items() if r == role)

    def save(self, path: Path) -> None:
        doc = {"format": MANIFEST_FORMAT, "version": 1, "identities": self.identities}
        path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: Path) -> Manifest:
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CredentialsError(f"cannot read {path}: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT:
            raise CredentialsError(f"{path} is not a seasnake identities file")
        identities = doc.get("identities")
        if not isinstance(identities, dict):
            raise CredentialsError(f"{path}: 'identities' must be an object")
        for name, role in identities.items():
            check_identity_name(str(name))
            if role not in ROLES:
                raise CredentialsError(f"{path}: identity {name!r} has unknown role {role!r}")
        return cls({str(k): str(v) for k, v in identities.items()})


def make_credentials(
    root: Path,
    actors: list[str],
    *,
    readers: tuple[str, ...] = ("reader",),
    operators: tuple[str, ...] = ("operator",),
    learners: tuple[str, ...] = ("learner",),
    replays: tuple[str, ...] = ("replay",),
    router_hosts: list[str] | None = None,
    days: float = 30.0,
) -> Manifest:
    """A fresh authority and every identity under ``root`` (an existing set is replaced).

    ``router_hosts`` are the names and addresses clients use to reach the router (its
    certificate must list them: clients verify the router's name); loopback and ``router`` (the
    compose service name) are always included.
    """
    roles: dict[str, str] = {"router": "router"}
    for role, names in (
        ("learner", learners), ("replay", replays), ("reader", readers),
        ("operator", operators), ("actor", tuple(actors)),
    ):  # fmt: skip
        for name in names:
            if name in roles or name == "ca":
                raise CredentialsError(f"identity {name!r} is given twice (or is reserved)")
            roles[check_identity_name(name)] = role
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(root, 0o700)
    authority = Authority.create(days)
    authority.save(root)
    hosts = list(dict.fromkeys([*DEFAULT_ROUTER_HOSTS, *(router_hosts or [])]))
    authority.issue(root, "router", days, hosts=hosts)
    for name in roles:
        if name != "router":
            authority.issue(root, name, days)
    manifest = Manifest(roles)
    manifest.save(root / "router" / MANIFEST)
    return manifest
