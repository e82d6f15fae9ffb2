"""A team's certificates and the router's access control: mutual TLS with one certificate per
robot, and default-deny rules that let each robot use only its own keys (``docs/design.md``
§8).

Layout of a team's certificate folder (:func:`create_team_certificates`, ``rfloc-certs``)::

    ca.pem ca.key                 the team CA (keep ca.key off the robots)
    emulator.pem emulator.key     the router's: SANs = the addresses the robots dial
    robot-<id>.pem robot-<id>.key one per robot, CN robot-<id>
    viewer.pem viewer.key         read-only clients: estimates and truth
    recorder.pem recorder.key     read-only clients that hear everything (rfloc-record)
    acl.json5                     the router's access_control section for the team

The router (the emulator) authenticates every link by its certificate's CN and applies
:func:`access_control`; what a robot may do is written out per robot because Zenoh's rules
cannot be templated by subject. This module is an adapter: it imports ``cryptography`` (only
when certificates are made or checked) and builds Zenoh configuration; the estimation core
never imports it.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import re
import socket
import ssl
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rfloc_agent.wire.protocol import Keys

CA = "ca"
EMULATOR = "emulator"
VIEWER = "viewer"
ROS2 = "ros2"
"""The ROS 2 face's certificate (``rfloc ros2``): read-only to the team, as a viewer."""
RECORDER = "recorder"
READ_ONLY = (VIEWER, ROS2)
"""The read-only clients' certificates a team gets by default."""
DEFAULT_DAYS = 365
"""Lifetime of the certificates made by :func:`create_team_certificates` [days]."""
CA_DAYS = 3650


def robot_name(robot_id: int) -> str:
    """The certificate name (CN and file stem) of robot ``robot_id``'s agent."""
    return f"robot-{robot_id}"


@dataclass(frozen=True)
class Identity:
    """A certificate and its private key in a team's folder."""

    name: str
    certificate: Path
    private_key: Path

    @classmethod
    def of(cls, folder: Path, name: str) -> Identity:
        folder = Path(folder).resolve()
        return cls(name, folder / f"{name}.pem", folder / f"{name}.key")


# ------------------------------------------------------------------------------ certificates
def create_team_certificates(
    folder: Path,
    robots: Iterable[int],
    addresses: Sequence[str],
    keys: Keys,
    days: int = DEFAULT_DAYS,
    viewers: Sequence[str] = READ_ONLY,
    new_ca: bool = False,
    recorders: Sequence[str] = (RECORDER,),
) -> list[Path]:
    """Make (or renew) a team's certificates and its router's access control in ``folder``.

    The CA is made once and reused by later calls (renewing the other certificates keeps the
    robots' trust), unless ``new_ca``. ``addresses`` are the IP addresses or host names that
    clients dial to reach the router; each goes into the emulator certificate's SANs.

    Returns the files written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    robots = sorted(set(int(r) for r in robots))
    if not robots:
        raise ValueError("a team needs at least one robot")
    if not addresses:
        raise ValueError("give at least one address the robots dial (e.g. 127.0.0.1)")
    ca = Identity.of(folder, CA)
    written: list[Path] = []
    if new_ca or not ca.certificate.exists():
        ca_key = _new_key()
        ca_cert = _certificate(f"rfloc team CA ({keys.prefix})", ca_key, None, CA_DAYS, ca=True)
        written += _write(ca, ca_cert, ca_key)
    else:
        ca_cert, ca_key = _load(ca)
    issuer = (ca_cert, ca_key)
    leaves = [(EMULATOR, addresses), *((robot_name(r), ()) for r in robots)]
    leaves += [(v, ()) for v in (*viewers, *recorders)]
    for name, sans in leaves:
        key = _new_key()
        cert = _certificate(name, key, issuer, days, sans=sans)
        written += _write(Identity.of(folder, name), cert, key)
    acl = folder / "acl.json5"
    acl.write_text(json.dumps(access_control(keys, robots, viewers, recorders), indent=2) + "\n")
    written.append(acl)
    return written


def _new_key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _certificate(name, key, issuer, days, ca=False, sans=()):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    issuer_cert, issuer_key = issuer if issuer is not None else (None, key)
    now = dt.datetime.now(dt.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer_cert.subject if issuer_cert is not None else subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
    )
    if ca:
        builder = builder.add_extension(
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
    else:
        builder = builder.add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        names = [_san(s) for s in sans] or [x509.DNSName(name)]
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _san(text: str):
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(text))
    except ValueError:
        return x509.DNSName(text)


def _write(identity: Identity, cert, key) -> list[Path]:
    from cryptography.hazmat.primitives import serialization

    identity.certificate.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    identity.private_key.touch(mode=0o600)
    identity.private_key.chmod(0o600)
    identity.private_key.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return [identity.certificate, identity.private_key]


def _load(identity: Identity):
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    cert = x509.load_pem_x509_certificate(identity.certificate.read_bytes())
    key = serialization.load_pem_private_key(identity.private_key.read_bytes(), password=None)
    return cert, key


# ----------------------------------------------------------------------------- access control
def access_control(
    keys: Keys,
    robots: Iterable[int],
    viewers: Sequence[str] = READ_ONLY,
    recorders: Sequence[str] = (RECORDER,),
) -> dict:
    """The router's ``access_control`` section for a team: default deny; robot ``i``
    (certificate CN ``robot-i``) may publish only its own row and estimate, declare only its
    own liveliness token, query only its own ranging keys and receive their replies, and
    subscribe only to the clock, its own received frames, the emulators' tokens and its own
    robot's tokens; a viewer may only subscribe to estimates, truth and the run's description
    (and query the latter); a recorder may subscribe to every key and token of the team and
    query the run's description, and put nothing. The emulator is the router: its own
    deliveries are not checked."""
    rules: list[dict] = []
    policies: list[dict] = []
    subjects: list[dict] = []

    def rule(rid: str, messages: list[str], flows: list[str], exprs: list[str]) -> str:
        rules.append(
            {
                "id": rid,
                "messages": messages,
                "flows": flows,
                "permission": "allow",
                "key_exprs": exprs,
            }
        )
        return rid

    interest = [keys.tx("*"), keys.estimate("*")]
    if recorders:  # their subscription to everything reaches the robots' publishers too
        interest.append(f"{keys.prefix}/**")
    queryables = [keys.range("*", "*")]
    for r in sorted(set(int(r) for r in robots)):
        name = robot_name(r)
        own = [keys.tx(r), keys.estimate(r)]
        received = [keys.clock, keys.rx(r)]
        ranging = [keys.range(r, "*")]
        tokens = [keys.agent_token(r)]
        seen = [keys.emulator_token(), keys.agent_token(r)]
        ids = [
            rule(f"{name}-publish", ["put"], ["ingress"], own),
            # a declared publisher learns of the router's interest (the emulator's wildcard
            # subscriptions) through this; it tells the robot where puts are wanted, and
            # nothing else: what it may put is the rule above
            rule(f"{name}-publisher", ["declare_subscriber"], ["egress"], interest),
            rule(f"{name}-subscribe", ["declare_subscriber"], ["ingress"], received),
            rule(f"{name}-receive", ["put"], ["egress"], received),
            rule(f"{name}-range", ["query"], ["ingress"], ranging),
            rule(f"{name}-range-reply", ["reply"], ["egress"], ranging),
            rule(f"{name}-range-queryable", ["declare_queryable"], ["egress"], queryables),
            rule(f"{name}-token", ["liveliness_token"], ["ingress"], tokens),
            rule(
                f"{name}-liveliness",
                ["declare_liveliness_subscriber", "liveliness_query"],
                ["ingress"],
                seen,
            ),
            rule(f"{name}-liveliness-seen", ["liveliness_token"], ["egress"], seen),
        ]
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": f"{name}-policy", "rules": ids, "subjects": [name]})
    watched = [keys.estimate("*"), keys.truth, keys.run_info]
    if viewers:
        ids = [
            rule("viewer-subscribe", ["declare_subscriber"], ["ingress"], watched),
            rule("viewer-receive", ["put"], ["egress"], watched),
            rule("viewer-run-info", ["query"], ["ingress"], [keys.run_info]),
            rule("viewer-run-info-reply", ["reply"], ["egress"], [keys.run_info]),
        ]
        for v in viewers:
            subjects.append({"id": v, "cert_common_names": [v]})
        policies.append({"id": "viewer-policy", "rules": ids, "subjects": list(viewers)})
    if recorders:
        everything, tokens = [f"{keys.prefix}/**"], [f"{keys.prefix}/alive/**"]
        ids = [
            rule("recorder-subscribe", ["declare_subscriber"], ["ingress"], everything),
            rule("recorder-receive", ["put"], ["egress"], everything),
            rule("recorder-run-info", ["query"], ["ingress"], [keys.run_info]),
            rule("recorder-run-info-reply", ["reply"], ["egress"], [keys.run_info]),
            rule(
                "recorder-liveliness",
                ["declare_liveliness_subscriber", "liveliness_query"],
                ["ingress"],
                tokens,
            ),
            rule("recorder-liveliness-seen", ["liveliness_token"], ["egress"], tokens),
        ]
        for r in recorders:
            subjects.append({"id": r, "cert_common_names": [r]})
        policies.append({"id": "recorder-policy", "rules": ids, "subjects": list(recorders)})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# ------------------------------------------------------------------------------ zenoh config
def apply_router_tls(config, folder: Path, acl: dict | None) -> None:
    """Make the ``zenoh.Config`` of the router (the emulator) require mutual TLS with the
    team's CA, with the emulator's certificate, and apply ``acl`` (None: no access
    control)."""
    _apply_tls(config, folder, EMULATOR, "listen")
    if acl is not None:
        config.insert_json5("access_control", json.dumps(acl))


def apply_client_tls(config, folder: Path, name: str) -> None:
    """Make a client's ``zenoh.Config`` authenticate as ``name`` (``robot-<id>``, ``viewer``)
    with the team's CA over mutual TLS."""
    _apply_tls(config, folder, name, "connect")


def _apply_tls(config, folder: Path, name: str, side: str) -> None:
    """Zenoh's ``transport/link/tls`` for identity ``name`` on the ``listen`` or ``connect``
    side. Paths are absolute: Zenoh resolves them against the working directory."""
    folder = Path(folder).resolve()
    me = Identity.of(folder, name)
    _need(folder / f"{CA}.pem", me.certificate, me.private_key)
    tls = {
        "root_ca_certificate": str(folder / f"{CA}.pem"),
        f"{side}_certificate": str(me.certificate),
        f"{side}_private_key": str(me.private_key),
        "enable_mtls": True,
        "close_link_on_expiration": True,
    }
    config.insert_json5("transport/link/tls", json.dumps(tls))


def _need(*paths: Path) -> None:
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise ValueError(f"missing certificate file(s): {', '.join(missing)} (see rfloc certs)")


# --------------------------------------------------------------------------------- diagnosis
def check_identity(folder: Path, name: str, now: dt.datetime | None = None) -> list[str]:
    """What is wrong with identity ``name`` of a team's folder, in words (empty: nothing):
    files missing or unreadable, a certificate not yet valid or expired, not issued by the
    folder's CA, or a key that does not belong to it."""
    folder = Path(folder).resolve()
    me, ca = Identity.of(folder, name), Identity.of(folder, CA)
    problems = []
    for p in (ca.certificate, me.certificate, me.private_key):
        if not p.is_file():
            problems.append(f"{p}: missing")
    if problems:
        return problems
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import serialization

        ca_cert = x509.load_pem_x509_certificate(ca.certificate.read_bytes())
        cert = x509.load_pem_x509_certificate(me.certificate.read_bytes())
        key = serialization.load_pem_private_key(me.private_key.read_bytes(), password=None)
    except (ValueError, TypeError) as exc:
        return [f"{folder}: cannot read the certificates of {name!r}: {exc}"]
    now = now or dt.datetime.now(dt.UTC)
    for what, c, path in (("certificate", cert, me.certificate), ("CA", ca_cert, ca.certificate)):
        if now < c.not_valid_before_utc:
            problems.append(f"{path}: the {what} is not valid before {c.not_valid_before_utc}")
        if now > c.not_valid_after_utc:
            problems.append(f"{path}: the {what} expired on {c.not_valid_after_utc}")
    try:
        cert.verify_directly_issued_by(ca_cert)
    except Exception:  # cryptography raises several types
        problems.append(f"{me.certificate}: not issued by the team CA {ca.certificate}")
    if key.public_key().public_numbers() != cert.public_key().public_numbers():
        problems.append(f"{me.private_key}: not the key of {me.certificate}")
    return problems


def why_refused(folder: Path, name: str, endpoint: str, timeout_s: float = 3.0) -> str:
    """Why a TLS connection of identity ``name`` to ``endpoint`` (``tls/<host>:<port>``) does
    not come up, in words: the local files' problems, else the TLS handshake's own error
    (the router's certificate not trusted or not naming the address dialled, our certificate
    refused, nothing listening)."""
    problems = check_identity(folder, name)
    if problems:
        return "; ".join(problems)
    scheme, _, address = endpoint.partition("/")
    if scheme != "tls":
        return f"{endpoint} is not a tls/ endpoint"
    host, _, port = address.rpartition(":")
    host = host.strip("[]")
    folder = Path(folder).resolve()
    me = Identity.of(folder, name)
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.load_verify_locations(folder / f"{CA}.pem")
    context.load_cert_chain(me.certificate, me.private_key)
    try:
        with (
            socket.create_connection((host, int(port)), timeout=timeout_s) as raw,
            context.wrap_socket(raw, server_hostname=host) as tls,
        ):
            tls.settimeout(timeout_s)
            try:  # TLS 1.3: a refused client certificate shows at the first read
                tls.recv(1)
            except TimeoutError:
                return "the TLS handshake succeeded: the router may have refused the link later"
            except ssl.SSLError as exc:
                return f"the router refused this certificate ({name}): {exc.reason or exc}"
            return "the TLS handshake succeeded: the router closed the link afterwards"
    except ssl.SSLCertVerificationError as exc:
        return f"the router's certificate is not accepted: {exc.verify_message}"
    except ssl.SSLError as exc:
        return f"TLS error: {exc.reason or exc}"
    except OSError as exc:
        return f"cannot reach {host}:{port}: {exc}"


# ------------------------------------------------------------------------------ denials
ACL_TRACE = "zenoh::net::routing::interceptor::access_control=trace"
"""The Zenoh log directive under which the router writes each access-control decision; the
emulator enables it under access control and counts the denials
(``radio_emulator.emulator.zenoh_log``)."""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_DECISION = re.compile(
    r"ThreadId\((?P<thread>\d+)\).* (?P<zid>[0-9a-f]+) on (?P<subject>\S+) is "
    r"(?P<verdict>authorized|unauthorized) to (?P<action>.+?) on (?P<key>\S+)\s*$"
)
_CACHING = re.compile(
    r"ThreadId\((?P<thread>\d+)\).*ACL \((?P<flow>ingress|egress)\): caching permissions "
    r"for `(?P<key>[^`]*)`"
)
_CN = re.compile(r"CertCommonName\(([^)]*)\)")
_INTERFACE = re.compile(r"Interface\(([^)]*)\)")


@dataclass(frozen=True)
class Denial:
    """What the router's access control refused a peer.

    Attributes
    ----------
    peer : str
        The certificate's common name (``robot-2``), or the Zenoh id of a peer without one.
    action : str
        Zenoh's name of what was refused and its direction, e.g. ``Put (ingress)``; for a
        declared key, ``"use"``.
    key : str
        The key expression.
    interface : str
        The network interface of the link (empty if Zenoh did not name one).
    declared : bool
        True when the peer declared ``key`` (a publisher, a subscriber, a key name) and may do
        nothing with it from its side: Zenoh then decides once for the declaration and writes
        nothing for the messages that use it.
    """

    peer: str
    action: str
    key: str
    interface: str = ""
    declared: bool = False

    def __str__(self) -> str:
        who = f"{self.peer} (interface {self.interface})" if self.interface else self.peer
        if self.declared:
            return f"{who} declared {self.key} but may not use it"
        return f"{who} may not {self.action} on {self.key}"


class AccessDecisions:
    """The denials in Zenoh's access-control trace (:data:`ACL_TRACE`), read line by line.

    Zenoh 1.x writes one line per decision, e.g. (colour codes removed)::

        ... ThreadId(11) ...access_control: 5e0f on Interface(lo)+CertCommonName(robot-2)
        +Transport(Tls)+5e0f is unauthorized to Put (ingress) on rfloc/default/air/tx/3

    A message on a key given in full is decided, and written, one by one. A key the peer
    declares is decided once for every action (``ACL (ingress): caching permissions for `K`
    ...`` and one line per action from the same thread); its messages are then not written.
    Such a declaration is a denial when the peer may do nothing from its side (no ingress
    action allowed) on a key that is not a part of the team's keys (a client declares
    ``<prefix>/robot`` to name ``<prefix>/robot/*/estimate`` shortly, say).

    Parameters
    ----------
    team_keys : sequence of str
        The team's key expressions (with ``*`` chunks); a declared key whose chunks begin
        one of them, and are fewer, is such a part.
    """

    def __init__(self, team_keys: Sequence[str]) -> None:
        self._team = [k.split("/") for k in team_keys]
        self._caching: dict[str, _Caching] = {}

    @property
    def caching(self) -> bool:
        """True while a declaration's decisions are being read."""
        return bool(self._caching)

    def feed(self, line: str) -> Denial | None:
        """The denial ``line`` completes, if any."""
        line = _ANSI.sub("", line)
        m = _DECISION.search(line)
        if m is None:
            c = _CACHING.search(line)
            if c is None:
                return None
            done = self._caching.pop(c["thread"], None)
            self._caching[c["thread"]] = _Caching(c["key"], ingress=c["flow"] == "ingress")
            return self._close(done)
        denial = _denial(m)
        block = self._caching.get(m["thread"])
        if block is not None:
            if m["key"] == block.key:
                block.peer = denial
                block.allowed |= m["verdict"] == "authorized"
                return None
            return self._close(self._caching.pop(m["thread"])) or self._message(m, denial)
        return self._message(m, denial)

    @staticmethod
    def _message(m: re.Match, denial: Denial) -> Denial | None:
        return denial if m["verdict"] == "unauthorized" else None

    def _close(self, block: _Caching | None) -> Denial | None:
        if block is None or not block.ingress or block.allowed or block.peer is None:
            return None
        if self._part(block.key):
            return None
        p = block.peer
        return Denial(p.peer, "use", block.key, p.interface, declared=True)

    def _part(self, key: str) -> bool:
        chunks = key.split("/")
        return any(
            len(chunks) < len(team)
            and all(a == b or b == "*" for a, b in zip(chunks, team, strict=False))
            for team in self._team
        )


@dataclass
class _Caching:
    key: str
    ingress: bool
    allowed: bool = False
    peer: Denial | None = None


def _denial(m: re.Match) -> Denial:
    cn, interface = _CN.search(m["subject"]), _INTERFACE.search(m["subject"])
    return Denial(
        peer=cn.group(1) if cn else m["zid"],
        action=m["action"],
        key=m["key"],
        interface=interface.group(1) if interface else "",
    )


def team_key_expressions(keys: Keys) -> list[str]:
    """Every key expression a team uses (with ``*`` chunks)."""
    return [
        keys.clock,
        keys.truth,
        keys.tx("*"),
        keys.rx("*"),
        keys.estimate("*"),
        keys.range("*", "*"),
        keys.emulator_token(),
        keys.agent_token("*"),
    ]
