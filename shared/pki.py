"""A fleet's public-key infrastructure: one CA per fleet and one certificate per node,
made with the `cryptography` package (never the openssl command).

    DIR/ca.crt, DIR/ca.key             the fleet CA            CN cornet/<fleet>/ca
    DIR/<node>.crt, DIR/<node>.key     one per node            CN cornet/<fleet>/<node>

with ``/`` in the node name written ``-`` in file names (``agent/1`` -> ``agent-1.crt``).
The common name mirrors the node's key root (``cornet/<fleet>/agent/1``): it is what the
Zenoh access-control policies (shared/policy.py) name as their subjects, so it carries
the fleet and the node and nothing else. Keys are Ed25519: the coordinator's TLS key is
also the key that signs ASSIGN and CLOCK (shared/signing.py), verified against its
certificate. Private keys are written 0600 and atomically (a temporary file in the same
directory, renamed over the target): a reader never sees half a key.

Loading (`load_node`) checks what a process is about to trust, and every failure is a
`ScenarioError` naming the file and the reason: missing or unreadable, not PEM, a
certificate not issued by this CA, for another fleet or another node, expired or not yet
valid, or a key that does not belong to the certificate.
"""
from __future__ import annotations

import datetime as _dt
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ed25519
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from .errors import ScenarioError
from .keys import check_fleet
from .policy import check_node, common_name, parse_common_name

CA_DAYS = 3650
NODE_DAYS = 365
_ORG = "cornet"


def file_stem(node: str) -> str:
    return check_node(node).replace("/", "-")


def cert_path(pki_dir: str | Path, node: str) -> Path:
    return Path(pki_dir) / f"{file_stem(node)}.crt"


def key_path(pki_dir: str | Path, node: str) -> Path:
    return Path(pki_dir) / f"{file_stem(node)}.key"


def ca_cert_path(pki_dir: str | Path) -> Path:
    return Path(pki_dir) / "ca.crt"


def ca_key_path(pki_dir: str | Path) -> Path:
    return Path(pki_dir) / "ca.key"


def crl_path(pki_dir: str | Path) -> Path:
    return Path(pki_dir) / "ca.crl"


# --------------------------------------------------------------------------- writing
def _write_private(path: Path, data: bytes, mode: int) -> None:
    """Atomic write with `mode` from the first byte on (mkstemp creates 0600)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _pem_key(key: ed25519.Ed25519PrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, _ORG),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


def init_ca(pki_dir: str | Path, fleet: str, days: int = CA_DAYS, force: bool = False) -> Path:
    """Write a fleet CA (DIR/ca.crt 0644, DIR/ca.key 0600). Refuses to replace an existing
    CA key unless `force`: every certificate it issued would stop verifying."""
    check_fleet(fleet)
    _check_days(days)
    d = Path(pki_dir)
    if ca_key_path(d).exists() and not force:
        raise ScenarioError(f"{ca_key_path(d)}: a CA already exists here (every certificate it issued "
                            "depends on it); use another directory, or --force to replace it")
    key = ed25519.Ed25519PrivateKey.generate()
    name = _name(f"cornet/{fleet}/ca")
    now = _now()
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5)).not_valid_after(now + _dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(ski, critical=False)
            .sign(key, None))
    _write_private(ca_key_path(d), _pem_key(key), 0o600)
    _write_private(ca_cert_path(d), cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return ca_cert_path(d)


def issue(pki_dir: str | Path, node: str, days: int = NODE_DAYS, *, not_before: _dt.datetime | None = None,
          not_after: _dt.datetime | None = None, sans: tuple[str, ...] = (),
          out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Issue DIR/<node>.crt and DIR/<node>.key from the CA in DIR; returns their paths.

    `not_before` / `not_after` override the validity (tests make expired certificates);
    `sans` are extra subject alternative names (IP addresses or DNS names) for peers that
    verify the listener's name (``verify_name_on_connect``); `out_dir` writes the node's
    files elsewhere than the CA's directory."""
    check_node(node)
    _check_days(days)
    d = Path(pki_dir)
    ca, ca_key = check_ca_key(d)
    key = ed25519.Ed25519PrivateKey.generate()
    now = _now()
    nb = not_before or (now - _dt.timedelta(minutes=5))
    na = not_after or (now + _dt.timedelta(days=days))
    names: list[x509.GeneralName] = [x509.UniformResourceIdentifier(f"cornet:{ca.fleet}/{node}")]
    for s in sans:
        import ipaddress
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(s)))
        except ValueError:
            names.append(x509.DNSName(s))
    cert = (x509.CertificateBuilder().subject_name(_name(common_name(ca.fleet, node)))
            .issuer_name(ca.cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(nb).not_valid_after(na)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            # every cornet process both listens and dials: server and client authentication
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.cert.public_key()), critical=False)
            .sign(ca_key, None))
    o = Path(out_dir) if out_dir is not None else d
    kp, cp = key_path(o, node), cert_path(o, node)
    _write_private(kp, _pem_key(key), 0o600)
    _write_private(cp, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return cp, kp


def check_ca_key(pki_dir: str | Path) -> tuple["FleetCA", ed25519.Ed25519PrivateKey]:
    """The CA of DIR and its key, checked to belong together (what issuing needs)."""
    d = Path(pki_dir)
    ca = load_ca(d)
    ca_key = _load_key(ca_key_path(d))
    if ca_key.public_key().public_bytes_raw() != ca.cert.public_key().public_bytes_raw():
        raise ScenarioError(f"{ca_key_path(d)}: this key does not belong to {ca_cert_path(d)}")
    return ca, ca_key


def _check_days(days) -> None:
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= 36500:
        raise ScenarioError(f"--days {days!r} must be a whole number of days from 1 to 36500")


# --------------------------------------------------------------------------- revocation
CRL_DAYS = 3650


def revoke(pki_dir: str | Path, cert_file: str | Path, node: str | None = None) -> tuple[int, str]:
    """Add the certificate in `cert_file` (issued by the CA of DIR) to DIR/ca.crl, the fleet's
    certificate revocation list, signed by the CA key and rewritten atomically; returns its
    (serial, node); `node`, when given, must be the certificate's. Revoking an already revoked
    certificate changes nothing."""
    d = Path(pki_dir)
    ca, ca_key = check_ca_key(d)
    cp = Path(cert_file)
    cert = _load_cert(cp)
    node = verify_node_cert(ca, cert, cp, node, check_revoked=False, check_date=False)
    old = load_crl(ca) if crl_path(d).exists() else None
    now = _now()
    b = (x509.CertificateRevocationListBuilder().issuer_name(ca.cert.subject)
         .last_update(now - _dt.timedelta(minutes=5)).next_update(now + _dt.timedelta(days=CRL_DAYS)))
    serials = set()
    for r in (old or []):
        serials.add(r.serial_number)
        b = b.add_revoked_certificate(r)
    if cert.serial_number not in serials:
        b = b.add_revoked_certificate(x509.RevokedCertificateBuilder().serial_number(cert.serial_number)
                                      .revocation_date(now).build())
    crl = b.sign(ca_key, None)
    _write_private(crl_path(d), crl.public_bytes(serialization.Encoding.PEM), 0o644)
    return cert.serial_number, node


def load_crl(ca: "FleetCA") -> x509.CertificateRevocationList | None:
    """The CRL beside the CA certificate (None without one), checked: signed by this CA."""
    path = crl_path(ca.path.parent)
    if not path.exists():
        return None
    data = _read(path, "revocation list")
    try:
        crl = x509.load_pem_x509_crl(data)
    except ValueError as exc:
        raise ScenarioError(f"{path}: not a PEM revocation list ({exc})") from None
    if crl.issuer != ca.cert.subject or not crl.is_signature_valid(ca.cert.public_key()):
        raise ScenarioError(f"{path}: not signed by the fleet CA {ca.path}")
    return crl


def revoked_serials(ca: "FleetCA") -> frozenset[int]:
    crl = load_crl(ca)
    return frozenset(r.serial_number for r in crl) if crl is not None else frozenset()


# --------------------------------------------------------------------------- loading
def _read(path: Path, what: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: {what} not found") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None


def _load_cert(path: Path) -> x509.Certificate:
    data = _read(path, "certificate")
    try:
        return x509.load_pem_x509_certificate(data)
    except ValueError as exc:
        raise ScenarioError(f"{path}: not a PEM certificate ({exc})") from None


def _load_key(path: Path) -> ed25519.Ed25519PrivateKey:
    data = _read(path, "private key")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"{path}: not an unencrypted PEM private key ({exc})") from None
    if not isinstance(key, ed25519.Ed25519PrivateKey):
        raise ScenarioError(f"{path}: a {type(key).__name__}; cornet keys are Ed25519 (cornet pki issue)")
    return key


def _cn(cert: x509.Certificate) -> str:
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def _check_validity(cert: x509.Certificate, path: Path, now: _dt.datetime | None = None) -> None:
    now = now or _now()
    if now < cert.not_valid_before_utc:
        raise ScenarioError(f"{path}: not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC")
    if now > cert.not_valid_after_utc:
        raise ScenarioError(f"{path}: expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")


@dataclass(frozen=True)
class FleetCA:
    path: Path
    cert: x509.Certificate
    fleet: str


def load_ca(pki_dir: str | Path) -> FleetCA:
    """The fleet CA certificate of DIR, checked: a cornet CA (CN cornet/<fleet>/ca), self-signed, in date."""
    path = ca_cert_path(pki_dir)
    cert = _load_cert(path)
    cn = _cn(cert)
    parts = cn.split("/")
    if len(parts) != 3 or parts[0] != "cornet" or parts[2] != "ca":
        raise ScenarioError(f"{path}: common name {cn!r} is not a cornet fleet CA (cornet/<fleet>/ca)")
    try:
        cert.verify_directly_issued_by(cert)
    except (ValueError, TypeError, InvalidSignature):
        raise ScenarioError(f"{path}: not a self-signed CA certificate") from None
    _check_validity(cert, path)
    return FleetCA(path, cert, parts[1])


@dataclass(frozen=True)
class NodeIdentity:
    """A node's checked certificate and key files (what its Zenoh TLS config points at)."""
    ca: FleetCA
    node: str
    cert_path: Path
    key_path: Path
    cert: x509.Certificate
    key: ed25519.Ed25519PrivateKey | None

    @property
    def common_name(self) -> str:
        return _cn(self.cert)


def verify_node_cert(ca: FleetCA, cert: x509.Certificate, path: Path, node: str | None,
                     now: _dt.datetime | None = None, check_revoked: bool = True, check_date: bool = True) -> str:
    """Check that `cert` (read from `path`) was issued by `ca`, is in date, is not on the CA's
    revocation list (ca.crl beside ca.crt, when there is one) and names a node of ca's fleet
    (`node` when given); return the node name."""
    try:
        cert.verify_directly_issued_by(ca.cert)
    except (ValueError, TypeError, InvalidSignature):
        raise ScenarioError(f"{path}: not issued by the fleet CA {ca.path} (another CA?)") from None
    if check_date:
        _check_validity(cert, path, now)
    if check_revoked and cert.serial_number in revoked_serials(ca):
        raise ScenarioError(f"{path}: revoked (serial {cert.serial_number:x} is on {crl_path(ca.path.parent)})")
    got = parse_common_name(_cn(cert))
    if got is None:
        raise ScenarioError(f"{path}: common name {_cn(cert)!r} is not a cornet node (cornet/<fleet>/<node>)")
    if got[0] != ca.fleet:
        raise ScenarioError(f"{path}: a certificate of fleet {got[0]!r}, this is fleet {ca.fleet!r}")
    if node is not None and got[1] != node:
        raise ScenarioError(f"{path}: the certificate of {got[1]!r}, expected {node!r}")
    return got[1]


def load_node(pki_dir: str | Path, node: str, fleet: str | None = None, with_key: bool = True,
              cert_file: str | Path | None = None, key_file: str | Path | None = None) -> NodeIdentity:
    """Load and check a node's certificate (and key) against DIR/ca.crt; see the module doc."""
    check_node(node)
    ca = load_ca(pki_dir)
    if fleet is not None and ca.fleet != fleet:
        raise ScenarioError(f"{ca.path}: the CA of fleet {ca.fleet!r}, this is fleet {fleet!r}")
    cp = Path(cert_file) if cert_file else cert_path(pki_dir, node)
    kp = Path(key_file) if key_file else key_path(pki_dir, node)
    cert = _load_cert(cp)
    verify_node_cert(ca, cert, cp, node)
    key = None
    if with_key:
        key = _load_key(kp)
        if key.public_key().public_bytes_raw() != cert.public_key().public_bytes_raw():
            raise ScenarioError(f"{kp}: this key does not belong to {cp}")
    return NodeIdentity(ca, node, cp, kp, cert, key)


def public_key_of(ident: NodeIdentity) -> ed25519.Ed25519PublicKey:
    pk = ident.cert.public_key()
    if not isinstance(pk, ed25519.Ed25519PublicKey):
        raise ScenarioError(f"{ident.cert_path}: not an Ed25519 certificate")
    return pk
