"""``home-emergency certs``: a CA, one certificate per role, and the Zenoh configs using them.

Writes into ``--out DIR``::

    ca.crt ca.key                      the robot's own certificate authority
    <role>.crt <role>.key              one per role (CN = role): robot, backend, skills,
                                       perception, world_model, tree, monitor
    zenoh-hub.json5                    the listening process: mutual TLS + access control
    zenoh-<role>.json5                 a component process or a monitor connecting to it

Keys are ECDSA P-256, made with the ``cryptography`` package (the same OpenSSL
the openssl command line uses); private keys are written mode 0600. The CA key
is needed only to issue more certificates: keep it off the robot.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
from pathlib import Path

from interfaces.keys import Keys
from interfaces.security import (
    HUB_ROLE,
    ROLE_NAMES,
    TlsFiles,
    common_name,
    hub_config,
    member_config,
    render_json5,
)
from robot_app.config import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="directory to write into")
    p.add_argument("--robot-id", default="robot", help="robot id in the key expressions")
    p.add_argument("--namespace", default="homeemergency")
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="where the hub listens (default tls/127.0.0.1:7448); repeat for several",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="what the others dial (default: the first --listen endpoint)",
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="extra DNS name or IP address of the robot for its certificate (repeatable)",
    )
    p.add_argument(
        "--paths",
        type=Path,
        default=None,
        help="directory the configs should name for the certificates "
        "(default: --out; e.g. /etc/home-emergency/tls when copying them there)",
    )
    p.add_argument("--days", type=int, default=825, help="validity of the role certificates")
    p.add_argument("--force", action="store_true", help="overwrite an existing CA")


def _write(path: Path, data: bytes, private: bool = False) -> None:
    if private:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(path, 0o600)
    else:
        path.write_bytes(data)


def _san(hosts: list[str]) -> list[object]:
    from cryptography import x509

    names: list[object] = []
    for h in dict.fromkeys(["localhost", "127.0.0.1", "::1", *hosts]):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return names


def make_certs(out: Path, hosts: list[str], days: int = 825, force: bool = False) -> None:
    """The CA and one certificate per role in ``out``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out.mkdir(parents=True, exist_ok=True)
    if (out / "ca.key").exists() and not force:
        raise ConfigError(f"--out: {out / 'ca.key'} exists; pass --force to make a new CA")
    now = datetime.datetime.now(datetime.UTC) - datetime.timedelta(minutes=5)

    def pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
        return key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "home-emergency CA")])
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(now + datetime.timedelta(days=3650))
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
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    _write(out / "ca.key", pem_key(ca_key), private=True)
    _write(out / "ca.crt", ca_cert.public_bytes(serialization.Encoding.PEM))
    ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    for role in ROLE_NAMES:
        key = ec.generate_private_key(ec.SECP256R1())
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
        builder = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name(role))]))
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ski), False
            )
        )
        if role != "monitor":
            # Any component process may be the one others connect to: it needs a server name.
            usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
            builder = builder.add_extension(
                x509.SubjectAlternativeName(_san(hosts)),  # type: ignore[arg-type]
                critical=False,
            )
        else:
            # rustls wants a subject alternative name on every end-entity certificate.
            builder = builder.add_extension(
                x509.SubjectAlternativeName([x509.DNSName("monitor")]), critical=False
            )
        cert = builder.add_extension(x509.ExtendedKeyUsage(usages), False).sign(
            ca_key, hashes.SHA256()
        )
        _write(out / f"{role}.key", pem_key(key), private=True)
        _write(out / f"{role}.crt", cert.public_bytes(serialization.Encoding.PEM))


def write_configs(
    out: Path, keys: Keys, listen: list[str], connect: list[str], paths: Path | None = None
) -> list[Path]:
    """``zenoh-hub.json5`` and one ``zenoh-<role>.json5`` per connecting role."""
    where = paths or out
    written = []
    hub = out / "zenoh-hub.json5"
    hub.write_text(
        render_json5(
            hub_config(keys, TlsFiles.in_dir(where, HUB_ROLE), listen),
            "The robot's hub (home-emergency run --zenoh THIS): mutual TLS, and access\n"
            "control enforced on every process and monitor that connects. Generated by\n"
            "`home-emergency certs` from the role table in interfaces/security.py.",
        ),
        encoding="utf-8",
    )
    written.append(hub)
    for role in ROLE_NAMES:
        if role == HUB_ROLE:
            continue
        path = out / f"zenoh-{role}.json5"
        path.write_text(
            render_json5(
                member_config(TlsFiles.in_dir(where, role), connect),
                f"A {role} process connecting to the robot's hub over mutual TLS\n"
                f"(certificate CN {common_name(role)!r}). Generated by `home-emergency certs`.",
            ),
            encoding="utf-8",
        )
        written.append(path)
    return written


def main(args: argparse.Namespace) -> int:
    listen = args.listen or ["tls/127.0.0.1:7448"]
    bad = [ep for ep in listen + args.connect if not ep.startswith(("tls/", "quic/"))]
    if bad:
        raise ConfigError(f"--listen/--connect: expected tls/HOST:PORT endpoints, got {bad[0]!r}")
    connect = args.connect or [listen[0].replace("0.0.0.0", "127.0.0.1")]
    keys = Keys(args.robot_id, args.namespace)
    make_certs(args.out, args.host, args.days, args.force)
    written = write_configs(args.out, keys, listen, connect, args.paths)
    print(f"CA and certificates for {', '.join(ROLE_NAMES)} in {args.out}")
    for p in written:
        print(f"  {p}")
    print("keep ca.key off the robot; it is needed only to issue more certificates")
    return 0


DEPLOY_TLS_DIR = Path("/etc/home-emergency/tls")
DEPLOY_LISTEN = ["tls/0.0.0.0:7448"]
DEPLOY_CONNECT = ["tls/robot.local:7448"]


def deploy_examples(keys: Keys | None = None) -> dict[str, str]:
    """The shipped ``config/deploy/zenoh-tls-*.json5``: what `certs` writes for a robot
    listening on the LAN with its certificates in /etc/home-emergency/tls."""
    keys = keys or Keys()
    hub = render_json5(
        hub_config(keys, TlsFiles.in_dir(DEPLOY_TLS_DIR, HUB_ROLE), DEPLOY_LISTEN),
        "Deployment: the robot's hub over mutual TLS with default-deny access control.\n"
        "Generated from the role table (interfaces/security.py) by robot_app.certs;\n"
        "`home-emergency certs --out DIR --listen tls/0.0.0.0:7448 --host NAME` writes\n"
        "the same with your own certificates. Regenerate, do not edit: a test checks it.",
    )
    monitor = render_json5(
        member_config(TlsFiles.in_dir(DEPLOY_TLS_DIR, "monitor"), DEPLOY_CONNECT),
        "Deployment: a caregiver's monitor connecting to the robot over mutual TLS\n"
        "(certificate CN 'monitor': may read alerts, outcomes, health, tree state and\n"
        "put alert/ack, nothing else). Generated by robot_app.certs; a test checks it.",
    )
    return {"zenoh-tls-acl.json5": hub, "zenoh-tls-monitor.json5": monitor}


def write_deploy_examples(directory: Path) -> None:
    for name, text in deploy_examples().items():
        (directory / name).write_text(text, encoding="utf-8")
