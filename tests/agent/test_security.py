"""A team's certificates and its router's access control, without a network: what
``rfloc-certs`` writes, what the checks find wrong, and what the rules let each robot do."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import socket
import ssl
import threading

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from rfloc_agent.net import certs_cli, security
from rfloc_agent.wire.protocol import Keys

KEYS = Keys("rfloc/lab")
ROBOTS = (1, 2, 3)


@pytest.fixture(scope="module")
def team(tmp_path_factory):
    folder = tmp_path_factory.mktemp("certs")
    security.create_team_certificates(folder, ROBOTS, ["127.0.0.1", "emu.lan"], KEYS, days=30)
    return folder


def load(folder, name) -> x509.Certificate:
    return x509.load_pem_x509_certificate((folder / f"{name}.pem").read_bytes())


def test_a_team_has_a_ca_an_emulator_one_certificate_per_robot_a_viewer_and_a_recorder(team):
    names = {p.name for p in team.iterdir()}
    want = {"ca", "emulator", "viewer", "ros2", "recorder", *(f"robot-{r}" for r in ROBOTS)}
    assert names == {f"{n}.{ext}" for n in want for ext in ("pem", "key")} | {"acl.json5"}
    ca = load(team, "ca")
    for name in want - {"ca"}:
        cert = load(team, name)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        cert.verify_directly_issued_by(ca)
        lifetime = cert.not_valid_after_utc - cert.not_valid_before_utc
        assert dt.timedelta(days=30) <= lifetime <= dt.timedelta(days=30, minutes=6)
        assert security.check_identity(team, name) == []
        assert (team / f"{name}.key").stat().st_mode & 0o077 == 0  # private keys: owner only
    sans = load(team, "emulator").extensions.get_extension_for_class(x509.SubjectAlternativeName)
    assert [str(ip) for ip in sans.value.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    assert sans.value.get_values_for_type(x509.DNSName) == ["emu.lan"]


def test_the_checks_name_an_expired_certificate_another_ca_and_a_foreign_key(team, tmp_path):
    later = dt.datetime.now(dt.UTC) + dt.timedelta(days=31)
    (problem,) = security.check_identity(team, "robot-2", now=later)
    assert "robot-2.pem: the certificate expired on" in problem
    other = tmp_path / "other"
    security.create_team_certificates(other, [2], ["127.0.0.1"], KEYS)
    (other / "ca.pem").write_bytes((team / "ca.pem").read_bytes())  # a robot of another CA
    assert any("not issued by the team CA" in p for p in security.check_identity(other, "robot-2"))
    (team / "stray").mkdir()
    stray = team / "stray"
    for name in ("ca.pem", "robot-1.pem"):
        (stray / name).write_bytes((team / name).read_bytes())
    (stray / "robot-1.key").write_bytes((team / "robot-2.key").read_bytes())
    assert any("not the key of" in p for p in security.check_identity(stray, "robot-1"))
    assert "missing" in security.check_identity(stray, "robot-9")[0]


def test_renewing_keeps_the_ca_and_new_ca_replaces_it(tmp_path):
    security.create_team_certificates(tmp_path, [1], ["127.0.0.1"], KEYS)
    ca = (tmp_path / "ca.pem").read_bytes()
    old = (tmp_path / "robot-1.pem").read_bytes()
    written = security.create_team_certificates(tmp_path, [1], ["127.0.0.1"], KEYS)
    assert (tmp_path / "ca.pem").read_bytes() == ca and tmp_path / "ca.pem" not in written
    assert (tmp_path / "robot-1.pem").read_bytes() != old
    assert security.check_identity(tmp_path, "robot-1") == []
    security.create_team_certificates(tmp_path, [1], ["127.0.0.1"], KEYS, new_ca=True)
    assert (tmp_path / "ca.pem").read_bytes() != ca


def rules_of(acl: dict, subject: str) -> list[dict]:
    (policy,) = [p for p in acl["policies"] if subject in p["subjects"]]
    return [r for r in acl["rules"] if r["id"] in policy["rules"]]


def allowed(acl: dict, subject: str, message: str, flow: str) -> set[str]:
    return {
        k
        for r in rules_of(acl, subject)
        if message in r["messages"] and flow in r["flows"]
        for k in r["key_exprs"]
    }


def test_access_control_denies_by_default_and_gives_each_robot_its_own_keys():
    acl = security.access_control(KEYS, ROBOTS)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in acl["rules"])
    p = KEYS.prefix
    assert allowed(acl, "robot-2", "put", "ingress") == {f"{p}/air/tx/2", f"{p}/robot/2/estimate"}
    assert allowed(acl, "robot-2", "declare_subscriber", "ingress") == {
        f"{p}/clock",
        f"{p}/air/rx/2",
    }
    assert allowed(acl, "robot-2", "put", "egress") == {f"{p}/clock", f"{p}/air/rx/2"}
    assert allowed(acl, "robot-2", "query", "ingress") == {f"{p}/air/range/2/*"}
    assert allowed(acl, "robot-2", "liveliness_token", "ingress") == {f"{p}/alive/agent/2/*"}
    assert allowed(acl, "viewer", "declare_subscriber", "ingress") == {
        f"{p}/robot/*/estimate",
        f"{p}/truth",
        f"{p}/run",
    }
    assert allowed(acl, "viewer", "query", "ingress") == {f"{p}/run"}  # the run's description
    assert allowed(acl, "viewer", "put", "ingress") == set()  # read-only
    # the ROS 2 face's certificate has the viewer's rights: it hears the team, puts nothing
    for message, flow in (("declare_subscriber", "ingress"), ("put", "ingress")):
        assert allowed(acl, "ros2", message, flow) == allowed(acl, "viewer", message, flow)
    assert allowed(acl, "ros2", "liveliness_token", "ingress") == set()
    # a recorder hears every key and token of the team, and puts nothing
    assert allowed(acl, "recorder", "declare_subscriber", "ingress") == {f"{p}/**"}
    assert allowed(acl, "recorder", "put", "egress") == {f"{p}/**"}
    assert allowed(acl, "recorder", "liveliness_token", "egress") == {f"{p}/alive/**"}
    assert allowed(acl, "recorder", "query", "ingress") == {f"{p}/run"}
    assert allowed(acl, "recorder", "put", "ingress") == set()
    assert allowed(acl, "recorder", "liveliness_token", "ingress") == set()
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {
        "robot-1": ["robot-1"],
        "robot-2": ["robot-2"],
        "robot-3": ["robot-3"],
        "viewer": ["viewer"],
        "ros2": ["ros2"],
        "recorder": ["recorder"],
    }
    # nothing lets a robot put the clock, the truth or anything of another robot
    for r in acl["rules"]:
        if "put" in r["messages"] and "ingress" in r["flows"]:
            assert not any("clock" in k or "truth" in k or "*" in k for k in r["key_exprs"])


def test_rfloc_certs_writes_the_folder_and_rejects_bad_options(tmp_path, capsys):
    out = tmp_path / "team"
    argv = [str(out), "--robots", "1-3,7", "--address", "127.0.0.1", "--prefix", "rfloc/lab"]
    assert certs_cli.main(argv) == 0
    assert {p.name for p in out.glob("robot-*.pem")} == {f"robot-{r}.pem" for r in (1, 2, 3, 7)}
    acl = json.loads((out / "acl.json5").read_text())
    assert acl == security.access_control(KEYS, (1, 2, 3, 7))
    assert "keep ca.key off the robots" in capsys.readouterr().out
    for bad in (["--robots", "1", "--days", "0"], ["--robots", "a-b"]):
        with pytest.raises(SystemExit) as refused:
            certs_cli.main([str(out), *bad, "--address", "127.0.0.1"])
        assert refused.value.code == 2
    assert certs_cli.robot_ids("1-3,7") == [1, 2, 3, 7]


# --------------------------------------------------------------------- denials in Zenoh's log
ZID = "5e0fbd2c"
SUBJECT = f"Interface(lo)+CertCommonName(robot-2)+Transport(Tls)+{ZID}"
HEAD = "2026-12-16T16:48:17.597670Z TRACE rx-1 ThreadId(11) "
TARGET = "zenoh::net::routing::interceptor::access_control: "


def decision(verdict: str, action: str, key: str, thread: int = 11) -> str:
    head = HEAD.replace("ThreadId(11)", f"ThreadId({thread})")
    return f"{head}{TARGET}{ZID} on {SUBJECT} is {verdict} to {action} on {key}\n"


def caching(flow: str, key: str, thread: int = 11) -> str:
    head = HEAD.replace("ThreadId(11)", f"ThreadId({thread})")
    return f"{head}{TARGET}ACL ({flow}): caching permissions for `{key}` ...\n"


def feed_all(lines) -> list[str]:
    decisions = security.AccessDecisions(security.team_key_expressions(KEYS))
    return [str(d) for d in map(decisions.feed, lines) if d is not None]


def test_a_refused_message_names_the_peer_what_and_where():
    line = decision("unauthorized", "Put (ingress)", KEYS.tx(3))
    coloured = "\x1b[2m" + line.replace(TARGET, TARGET + "\x1b[0m")
    for text in (line, coloured):
        denial = security.AccessDecisions([]).feed(text)
        assert denial == security.Denial("robot-2", "Put (ingress)", KEYS.tx(3), "lo")
    assert str(denial) == f"robot-2 (interface lo) may not Put (ingress) on {KEYS.tx(3)}"


def test_allowed_messages_and_other_lines_are_no_denials():
    assert (
        feed_all(
            [
                decision("authorized", "Put (ingress)", KEYS.tx(2)),
                f"{HEAD}{TARGET}Access control is enabled\n",
                decision("unauthorized", "Put (ingress)", KEYS.tx(3))[:120],  # a line cut short
                "",
            ]
        )
        == []
    )


def test_a_declared_key_the_peer_may_not_use_is_one_denial():
    """Zenoh decides every action once for a declared key; nothing allowed from the peer's
    side (ingress) on a key of the team is one denial, reported when the block ends."""
    key = KEYS.estimate(3)
    block = [caching("ingress", key)]
    block += [decision("unauthorized", f"{a} (ingress)", key) for a in ("Put", "Query")]
    block += [caching("egress", key), decision("unauthorized", "Put (egress)", key)]
    block += [decision("authorized", "Declare/Undeclare Subscriber (egress)", key)]
    after = decision("authorized", "Declare Subscriber (egress)", KEYS.estimate("*"))
    declared = f"robot-2 (interface lo) declared {key} but may not use it"
    assert feed_all(block + [after]) == [declared]


def test_declarations_with_a_use_or_of_a_part_of_a_key_are_no_denials():
    own = KEYS.tx(2)
    allowed = [caching("ingress", own), decision("unauthorized", "Query (ingress)", own)]
    allowed += [decision("authorized", "Put (ingress)", own), caching("egress", own)]
    part = f"{KEYS.prefix}/robot"  # a client's short name for <prefix>/robot/*/estimate
    named = [caching("ingress", part), decision("unauthorized", "Put (ingress)", part)]
    named += [caching("egress", part), decision("unauthorized", "Put (egress)", part)]
    end = decision("authorized", "Put (ingress)", own)
    assert feed_all(allowed + named + [end]) == []


def test_blocks_of_other_threads_do_not_mix():
    key = KEYS.rx(3)
    lines = [
        caching("ingress", key, thread=11),
        decision("authorized", "Put (ingress)", KEYS.tx(2), thread=12),  # another link's
        decision("unauthorized", "Declare/Undeclare Subscriber (ingress)", key, thread=11),
        decision("unauthorized", "Put (ingress)", KEYS.tx(4), thread=12),
        caching("egress", key, thread=11),
    ]
    assert feed_all(lines) == [
        f"robot-2 (interface lo) may not Put (ingress) on {KEYS.tx(4)}",
        f"robot-2 (interface lo) declared {key} but may not use it",
    ]


# --------------------------------------------------------------------- why a link is refused
class TlsRouter:
    """A one-connection TLS server on loopback with a team's emulator certificate, asking for
    a client certificate of the team's CA (or of ``client_ca``), as the router does."""

    def __init__(self, folder, client_ca=None) -> None:
        self.context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        self.context.load_cert_chain(folder / "emulator.pem", folder / "emulator.key")
        self.context.load_verify_locations(client_ca or folder / "ca.pem")
        self.context.verify_mode = ssl.CERT_REQUIRED
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"tls/127.0.0.1:{self.listener.getsockname()[1]}"
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.listener.settimeout(5.0)
        with contextlib.suppress(OSError), self.listener.accept()[0] as raw:
            with contextlib.suppress(ssl.SSLError, OSError):
                with self.context.wrap_socket(raw, server_side=True) as tls:
                    tls.settimeout(1.0)
                    with contextlib.suppress(OSError):
                        tls.recv(1)

    def close(self) -> None:
        self.thread.join(5.0)
        self.listener.close()


def test_a_router_certificate_that_does_not_name_the_dialled_address_is_said(tmp_path):
    folder = tmp_path / "certs"  # the emulator's certificate names emu.lan only
    security.create_team_certificates(folder, ROBOTS, ["emu.lan"], KEYS)
    router = TlsRouter(folder)
    try:
        why = security.why_refused(folder, "robot-2", router.endpoint)
    finally:
        router.close()
    assert why.startswith("the router's certificate is not accepted"), why
    assert "127.0.0.1" in why, why


def test_a_client_certificate_the_router_does_not_trust_is_said_refused(tmp_path, team):
    """The robot's own files agree (its certificate is of the CA it trusts), but the router
    trusts another CA for its clients (a half-done rotation, say)."""
    other = tmp_path / "other"
    security.create_team_certificates(other, ROBOTS, ["127.0.0.1"], KEYS)
    router = TlsRouter(team, client_ca=other / "ca.pem")
    try:
        why = security.why_refused(team, "robot-2", router.endpoint)
    finally:
        router.close()
    assert why.startswith("the router refused this certificate (robot-2)"), why
