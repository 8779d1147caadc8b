"""Who may do what on the robot's Zenoh network: roles, the access-control config, TLS.

One table (:func:`roles`) says, for every role, which keys it publishes,
subscribes to, serves, queries, and which liveliness tokens it declares or
watches. Everything else is generated from it, so the access-control rules
cannot drift from the keys in :mod:`interfaces.keys`:

* :func:`access_control` — Zenoh 1.10's ``access_control`` section, default
  deny, one policy per role, subjects matched by certificate common name;
* :func:`hub_config` / :func:`member_config` — Zenoh configs with mutual TLS
  for the process that listens (the hub, which enforces the rules) and for
  the processes and monitors that connect to it.

Zenoh checks each message kind separately (``put``, ``delete``,
``declare_subscriber``, ``query``, ``declare_queryable``, ``reply``,
``liveliness_token``, ``declare_liveliness_subscriber``, ``liveliness_query``),
on messages coming in from a subject (``ingress``) and going out to it
(``egress``); a role is granted exactly the kinds its traffic needs, both ways.

Alerts are also signed end to end (:class:`AlertSigner`, :class:`AlertVerifier`):
a monitor that acknowledges automatically checks that the alert was signed
by a certificate of the robot's CA whose role may raise alerts.
"""

from __future__ import annotations

import base64
import datetime
import ipaddress
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from interfaces.keys import SKILLS, Keys
from interfaces.messages import AlertSignature, SchemaError, decode

# Every message kind Zenoh 1.10's access control distinguishes.
ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)

# The skills served by the skills process (listen is served by perception).
ROBOT_SKILLS = tuple(s for s in SKILLS if s != "listen")

# Roles whose certificate may sign an alert (the alert skill runs in one of them).
ALERT_SIGNERS = ("skills", "robot")


@dataclass(frozen=True)
class Role:
    """What one kind of participant may do, as key expressions."""

    name: str
    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    watch: tuple[str, ...] = ()

    def rules(self) -> list[dict[str, Any]]:
        """Zenoh ACL rules (allow) granting exactly this role's traffic."""
        out: list[dict[str, Any]] = []

        def rule(what: str, messages: list[str], flow: str, keys: tuple[str, ...]) -> None:
            if keys:
                out.append(
                    {
                        "id": f"{self.name}-{what}-{flow}",
                        "messages": messages,
                        "flows": [flow],
                        "permission": "allow",
                        "key_exprs": sorted(set(keys)),
                    }
                )

        # A publisher learns of subscribers through their declarations (write-side
        # filtering); a querier likewise learns of queryables.
        rule("publish", ["put", "delete"], "ingress", self.publish)
        rule("publish", ["declare_subscriber"], "egress", self.publish)
        rule("subscribe", ["declare_subscriber"], "ingress", self.subscribe)
        rule("subscribe", ["put", "delete"], "egress", self.subscribe)
        rule("serve", ["declare_queryable", "reply"], "ingress", self.serve)
        rule("serve", ["query"], "egress", self.serve)
        rule("query", ["query"], "ingress", self.query)
        rule("query", ["reply", "declare_queryable"], "egress", self.query)
        rule("token", ["liveliness_token"], "ingress", self.tokens)
        rule("watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", self.watch)
        rule("watch", ["liveliness_token", "reply"], "egress", self.watch)
        return out


def roles(keys: Keys) -> dict[str, Role]:
    """The role table: every participant of the robot composition and the monitor."""
    k = keys
    backend_queryables = (
        k.backend_info,
        k.backend_step,
        k.backend_pose,
        k.backend_capture,
        k.sim_verify,
        k.sim_semantic,
    )
    all_skills = SKILLS
    table = [
        Role(
            "backend",
            publish=(k.pose, k.audio),
            serve=backend_queryables,
            tokens=(k.alive("backend"),),
            # As a service, its watchdog waits for every component of the composition.
            watch=(k.alive_all,),
        ),
        # A real robot's base driver (interfaces/base_driver.py), or the sim's kinematic base.
        Role(
            "base",
            publish=(k.base_odom, k.base_safety),
            subscribe=(k.base_cmd_vel,),
            serve=(k.base_info,),
            tokens=(k.alive("base"),),
        ),
        Role(
            "skills",
            publish=(
                *(k.skill_feedback(s) for s in ROBOT_SKILLS),
                *(k.skill_result(s) for s in ROBOT_SKILLS),
                k.alert,
                # the robot composition drives the base and republishes its pose
                k.base_cmd_vel,
                k.pose,
            ),
            subscribe=(
                *(k.skill_cancel(s) for s in ROBOT_SKILLS),
                k.alert_ack,
                k.base_odom,
                k.base_safety,
                k.camera,
            ),
            # backend/info: the robot composition's skills serve the home's map.
            serve=(*(k.skill_goal(s) for s in ROBOT_SKILLS), k.backend_info),
            query=(*backend_queryables, k.base_info),
            tokens=tuple(k.alive(s) for s in ROBOT_SKILLS),
            watch=(k.client_alive_all, k.alive_all),
        ),
        Role(
            "perception",
            publish=(
                k.skill_feedback("listen"),
                k.skill_result("listen"),
                k.audio_event,
                k.health("microphone"),
                k.health("camera"),
                # the microphone and camera drivers run with perception
                k.audio,
                k.camera,
            ),
            subscribe=(k.skill_cancel("listen"), k.audio, k.pose),
            serve=(k.skill_goal("listen"),),
            query=(k.backend_step, k.backend_pose),
            tokens=(k.alive("listen"),),
            watch=(k.client_alive_all, k.alive_all),
        ),
        Role(
            "world_model",
            publish=(k.world_posterior,),
            # Sounds from perception and the pose from the backend, each by one route;
            # verify results: the person's sightings for the routine database.
            subscribe=(k.world_observation, k.audio_event, k.pose, k.skill_result("verify")),
            serve=(k.world_query,),
            query=(k.backend_info,),
            tokens=(k.alive("world_model"),),
            watch=(k.alive_all,),
        ),
        Role(
            "tree",
            publish=(
                *(k.skill_cancel(s) for s in all_skills),
                k.tree_snapshot,
                k.outcome,
                k.health("tree"),
                k.world_observation,
            ),
            subscribe=(
                *(k.skill_feedback(s) for s in all_skills),
                *(k.skill_result(s) for s in all_skills),
                k.health_all,
                k.pose,
            ),
            # backend/info: the floor map the sequential confirmation picks standpoints on.
            query=(*(k.skill_goal(s) for s in all_skills), k.world_query, k.backend_info),
            tokens=(k.alive("tree"), k.client_alive_all),
            watch=(k.alive_all,),
        ),
        Role(
            "monitor",
            publish=(k.alert_ack,),
            subscribe=(k.alert, k.outcome, k.tree_snapshot, k.health_all, k.world_posterior),
            watch=(k.alive_all,),
        ),
    ]
    return {r.name: r for r in table}


# The role of the hub: all components in one process, or the process others connect to.
HUB_ROLE = "robot"
ROLE_NAMES = (HUB_ROLE, "backend", "base", "skills", "perception", "world_model", "tree", "monitor")


def common_name(role: str) -> str:
    """The certificate common name of a role (what the access-control subjects match)."""
    return role


def access_control(keys: Keys) -> dict[str, Any]:
    """Zenoh's ``access_control`` section: default deny, one policy per role by cert CN."""
    table = roles(keys)
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    for role in table.values():
        role_rules = role.rules()
        rules.extend(role_rules)
        subjects.append({"id": role.name, "cert_common_names": [common_name(role.name)]})
        policies.append(
            {"id": role.name, "rules": [r["id"] for r in role_rules], "subjects": [role.name]}
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


@dataclass(frozen=True)
class TlsFiles:
    """Where a participant's certificate, key and the CA certificate are."""

    ca: str
    cert: str
    key: str

    @classmethod
    def in_dir(cls, directory: str | Path, role: str) -> TlsFiles:
        d = Path(directory)
        return cls(str(d / "ca.crt"), str(d / f"{role}.crt"), str(d / f"{role}.key"))


def _tls(files: TlsFiles) -> dict[str, Any]:
    return {
        "root_ca_certificate": files.ca,
        "listen_private_key": files.key,
        "listen_certificate": files.cert,
        "connect_private_key": files.key,
        "connect_certificate": files.cert,
        "enable_mtls": True,
        "verify_name_on_connect": True,
    }


def _transport(files: TlsFiles, lease_ms: int) -> dict[str, Any]:
    # Only TLS links: a plain tcp endpoint added by mistake fails instead of opening.
    return {"link": {"protocols": ["tls"], "tx": {"lease": lease_ms}, "tls": _tls(files)}}


_NO_SCOUTING = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def hub_config(
    keys: Keys, files: TlsFiles, listen: list[str], lease_ms: int = 2000
) -> dict[str, Any]:
    """The listening process: mutual TLS and the access control it enforces on others."""
    return {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": []},
        "scouting": _NO_SCOUTING,
        "transport": _transport(files, lease_ms),
        "access_control": access_control(keys),
    }


def member_config(files: TlsFiles, connect: list[str], lease_ms: int = 2000) -> dict[str, Any]:
    """A component process or a monitor: a client of the hub over mutual TLS."""
    return {
        "mode": "client",
        "listen": {"endpoints": []},
        "connect": {"endpoints": list(connect)},
        "scouting": _NO_SCOUTING,
        "transport": _transport(files, lease_ms),
    }


def render_json5(doc: dict[str, Any], comment: str) -> str:
    """A config as JSON (valid JSON5) with a leading comment."""
    lines = "".join(f"// {line}\n" if line else "//\n" for line in comment.splitlines())
    return lines + json.dumps(doc, indent=2) + "\n"


# ---- endpoints -------------------------------------------------------------------------

_ENDPOINT = re.compile(r"^(?P<proto>[a-z0-9-]+)/(?P<addr>[^#?]*)")


def is_encrypted(endpoint: str) -> bool:
    return endpoint.startswith(("tls/", "quic/"))


def is_local_only(endpoint: str) -> bool:
    """Whether an endpoint can be reached only from this machine (loopback, unix socket)."""
    m = _ENDPOINT.match(endpoint)
    if m is None:
        return False
    proto, addr = m["proto"], m["addr"]
    if proto.startswith("unixsock"):
        return True
    host = addr.rsplit(":", 1)[0].strip("[]") if ":" in addr else addr
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposed_plaintext(listen: list[str]) -> list[str]:
    """Listen endpoints reachable from other machines without TLS."""
    return [ep for ep in listen if not is_encrypted(ep) and not is_local_only(ep)]


# ---- signed alerts ---------------------------------------------------------------------


class AlertSigner:
    """Signs alert payloads with a participant's private key (ECDSA P-256, SHA-256).

    The signature travels in the alert's Zenoh attachment with the signer's
    certificate, so a monitor can check both against the robot's CA.
    """

    def __init__(self, key_pem: bytes, cert_pem: bytes) -> None:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ec

        key = serialization.load_pem_private_key(key_pem, password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError("alert signing key: expected an EC private key")
        self._key = key
        self._cert_pem = cert_pem.decode("ascii")

    @classmethod
    def from_files(cls, files: TlsFiles) -> AlertSigner:
        return cls(Path(files.key).read_bytes(), Path(files.cert).read_bytes())

    def attachment(self, payload: bytes) -> bytes:
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec

        sig = self._key.sign(payload, ec.ECDSA(hashes.SHA256()))
        return AlertSignature(
            cert=self._cert_pem, sig=base64.b64encode(sig).decode("ascii")
        ).encode()


class AlertVerifier:
    """Checks that an alert was signed by a CA-issued certificate of an alert-raising role."""

    MAX_ATTACHMENT = 16384

    def __init__(self, ca_pem: bytes, signers: tuple[str, ...] = ALERT_SIGNERS) -> None:
        from cryptography import x509

        self._ca = x509.load_pem_x509_certificate(ca_pem)
        self._signers = signers

    @classmethod
    def from_file(cls, ca: str | Path) -> AlertVerifier:
        return cls(Path(ca).read_bytes())

    def check(self, payload: bytes, attachment: bytes | None) -> str | None:
        """``None`` when the alert is genuine, else why it is not (one short line)."""
        from cryptography import x509
        from cryptography.exceptions import InvalidSignature
        from cryptography.hazmat.primitives import hashes
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID

        if not attachment:
            return "unsigned"
        if len(attachment) > self.MAX_ATTACHMENT:
            return "signature attachment too large"
        try:
            doc = decode(AlertSignature, attachment)
        except SchemaError:
            return "not an alert signature"
        try:
            cert = x509.load_pem_x509_certificate(doc.cert.encode("ascii"))
            sig = base64.b64decode(doc.sig, validate=True)
        except (ValueError, TypeError, UnicodeEncodeError):
            return "malformed signature"
        try:
            cert.verify_directly_issued_by(self._ca)
        except (ValueError, TypeError, InvalidSignature):
            return "certificate not issued by the robot's CA"
        now = datetime.datetime.now(datetime.UTC)
        if not cert.not_valid_before_utc <= now <= cert.not_valid_after_utc:
            return "certificate expired or not yet valid"
        cns = [str(a.value) for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
        if not any(cn in {common_name(r) for r in self._signers} for cn in cns):
            return f"signed by {cns[0][:40] if cns else '?'!r}, a role that may not raise alerts"
        pub = cert.public_key()
        if not isinstance(pub, ec.EllipticCurvePublicKey):
            return "unsupported signature key"
        try:
            pub.verify(sig, payload, ec.ECDSA(hashes.SHA256()))
        except InvalidSignature:
            return "bad signature"
        return None
