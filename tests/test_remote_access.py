"""Remote access for real: a CA and certificates made here, a service on a TLS loopback endpoint with
mutual TLS and zenoh access control, and three clients: an operator (controls it), a viewer (a valid
certificate whose name is not an operator: reads status, cannot send ops, goals or labels) and a
client without a certificate (gets no service). The ACL is the one docs/remote-access.md shows."""
from __future__ import annotations

import datetime
import ipaddress
import json
import threading
import time
import uuid

import pytest

x509 = pytest.importorskip("cryptography.x509")
from cryptography.hazmat.primitives import hashes, serialization  # noqa: E402
from cryptography.hazmat.primitives.asymmetric import ec  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID  # noqa: E402

from labelbot.service.adapters.remote import ControlClient, ControlError, NoServiceError, RemoteControl  # noqa: E402
from labelbot.service.config.loader import ConfigError, check_zenoh, parse_config  # noqa: E402
from labelbot.wire import messages as m  # noqa: E402
from labelbot.wire.bus import Bus, DefaultBusSettings, ZenohConfig, free_port  # noqa: E402
from labelbot.wire.types import BaseGoal  # noqa: E402

OPERATOR_CN, VIEWER_CN, SERVICE_CN = "operator-laptop", "viewer-tablet", "robot"
STATUS = {"state": "collecting", "object": "toolbox", "points": 4, "views_saved": 2,
          "drivers": {"camera": "alive"}, "last_error": None}
WAIT_S = 10.0            # bounds every wait for something that must happen
QUIET_S = 1.5            # how long we watch for something that must not happen


# --- a CA and certificates ------------------------------------------------------------------------

def _pem_key(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_pki(d):
    """ca.pem, and <name>-cert.pem / <name>-key.pem for the service (SAN localhost, 127.0.0.1),
    the operator and the viewer, all signed by the CA."""
    now = datetime.datetime.now(datetime.UTC)
    valid = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=1))

    def name(cn):
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (x509.CertificateBuilder().subject_name(name("labelbot test CA")).issuer_name(name("labelbot test CA"))
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(valid[0]).not_valid_after(valid[1])
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    (d / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))

    def leaf(stem, cn, server):
        key = ec.generate_private_key(ec.SECP256R1())
        usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
        b = (x509.CertificateBuilder().subject_name(name(cn)).issuer_name(ca.subject).public_key(key.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(valid[0]).not_valid_after(valid[1])
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
             .add_extension(x509.ExtendedKeyUsage([usage]), critical=False))
        if server:
            b = b.add_extension(x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
        (d / f"{stem}-cert.pem").write_bytes(b.sign(ca_key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM))
        (d / f"{stem}-key.pem").write_bytes(_pem_key(key))

    leaf("robot", SERVICE_CN, True)
    leaf("operator", OPERATOR_CN, False)
    leaf("viewer", VIEWER_CN, False)


# --- the zenoh files (the shape docs/remote-access.md shows) ---------------------------------------

def service_zenoh_file(d, robot):
    p = f"labelbot/{robot}"
    body = {
        "transport": {"link": {"tls": {
            "root_ca_certificate": str(d / "ca.pem"),
            "listen_certificate": str(d / "robot-cert.pem"),
            "listen_private_key": str(d / "robot-key.pem"),
            "enable_mtls": True}}},
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": [
                # what every peer with a certificate of the CA may see: the service's publications,
                # tokens and queryables, and the answer to a status query
                {"id": "see", "permission": "allow", "flows": ["egress"],
                 "messages": ["put", "delete", "reply", "declare_queryable", "declare_subscriber",
                              "liveliness_token", "declare_liveliness_subscriber"],
                 "key_exprs": [f"{p}/**"]},
                {"id": "watch", "permission": "allow", "flows": ["ingress"],
                 "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                 "key_exprs": [f"{p}/**"]},
                {"id": "ask-status", "permission": "allow", "flows": ["ingress"], "messages": ["query"],
                 "key_exprs": [f"{p}/status", f"{p}/instance/*", f"{p}/instance/*/status"]},
                # operators may also send: control ops, base goals, labels (all of labelbot/<robot>/**)
                {"id": "operate", "permission": "allow", "flows": ["ingress"],
                 "messages": ["put", "delete", "query", "reply", "declare_queryable", "liveliness_token"],
                 "key_exprs": [f"{p}/**"]},
            ],
            "subjects": [
                {"id": "certified", "link_protocols": ["tls", "quic"]},
                {"id": "operators", "cert_common_names": [OPERATOR_CN]},
            ],
            "policies": [
                {"rules": ["see", "watch", "ask-status"], "subjects": ["certified"]},
                {"rules": ["operate"], "subjects": ["operators"]},
            ],
        },
    }
    path = d / f"service-{robot}.json5"
    path.write_text(json.dumps(body, indent=2))
    return str(path)


def client_zenoh_file(d, robot, stem):
    """A client (operator or viewer) with its certificate; it talks to the robot's certificate only."""
    body = {
        "transport": {"link": {"tls": {
            "root_ca_certificate": str(d / "ca.pem"),
            "connect_certificate": str(d / f"{stem}-cert.pem"),
            "connect_private_key": str(d / f"{stem}-key.pem"),
            "enable_mtls": True}}},
        "access_control": {
            "enabled": True, "default_permission": "deny",
            "rules": [{"id": "robot", "permission": "allow", "flows": ["ingress", "egress"],
                       "messages": ["put", "delete", "query", "reply", "declare_subscriber", "declare_queryable",
                                    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"],
                       "key_exprs": [f"labelbot/{robot}/**"]}],
            "subjects": [{"id": "the robot", "cert_common_names": [SERVICE_CN]}],
            "policies": [{"rules": ["robot"], "subjects": ["the robot"]}],
        },
    }
    path = d / f"{stem}-{robot}.json5"
    path.write_text(json.dumps(body, indent=2))
    return str(path)


# --- the service ------------------------------------------------------------------------------------

class Recorder:
    """The service's side: control handlers and a base_goal subscriber that record what arrived."""

    def __init__(self):
        self.calls, self.goals = [], []
        self.changed = threading.Condition()

    def _add(self, where, item):
        with self.changed:
            where.append(item)
            self.changed.notify_all()

    def handlers(self):
        def op(name):
            def h(*args):
                self._add(self.calls, (name, *args))
                return {"message": f"{name} accepted"}
            return h
        return {"status": lambda: dict(STATUS), **{k: op(k) for k in ("scan", "label", "cancel", "abort", "shutdown")}}

    def on_goal(self, rec):
        self._add(self.goals, rec)

    def wait(self, what, n, timeout_s):
        with self.changed:
            return self.changed.wait_for(lambda: len(what) >= n, timeout=timeout_s)


@pytest.fixture(scope="module")
def remote(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    make_pki(d)
    robot = f"r{uuid.uuid4().hex[:8]}"
    port = free_port()
    service_file = service_zenoh_file(d, robot)
    # the file passes labelbot's rule for listening beyond this machine, too
    check_zenoh(ZenohConfig(listen=("tls/0.0.0.0:7447",), remote_access=True, config_file=service_file))
    cfg = parse_config({"robot": {"name": robot},
                        "zenoh": {"listen": [f"tls/127.0.0.1:{port}"], "remote_access": True,
                                  "config_file": service_file}})
    rec = Recorder()
    with Bus(cfg) as bus:
        bus.subscribe("base_goal", rec.on_goal)
        control = RemoteControl(bus, rec.handlers(), status_period_s=0.2)
        try:
            yield {"dir": d, "robot": robot, "endpoint": f"tls/127.0.0.1:{port}", "rec": rec}
        finally:
            control.close()


def client_config(remote, stem):
    d, robot = remote["dir"], remote["robot"]
    return parse_config({"robot": {"name": robot},
                         "zenoh": {"connect": [remote["endpoint"]], "remote_access": True,
                                   "config_file": client_zenoh_file(d, robot, stem)}})


def send_goal(bus, x):
    payload, attachment = m.base_goal_to_cdr(BaseGoal(goal_id=int(x), x_m=x, y_m=0.0, yaw_rad=0.0), time.time_ns())
    bus.publish("base_goal", payload, attachment=attachment)


def watch_status(bus):
    beats = []
    bus.subscribe("status", lambda r: beats.append(json.loads(r.payload)))
    return beats


def wait_for(pred, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


# --- the clients ------------------------------------------------------------------------------------

def test_operator_controls_the_service(remote):
    rec = remote["rec"]
    cfg = client_config(remote, "operator")
    check_zenoh(cfg.zenoh, connect=("tls/robot.example:7447",))     # fit for a real remote robot too
    with Bus(cfg, listen=[]) as bus:
        beats = watch_status(bus)
        client = ControlClient(bus, remote["endpoint"])
        status = client.request("status", timeout_s=WAIT_S)
        assert status.pop("instance")["robot"] == remote["robot"] and status == STATUS
        assert client.answered_by is not None and client.answered_by.robot == remote["robot"]
        n = len(rec.calls)
        assert client.request("scan", timeout_s=WAIT_S) == {"message": "scan accepted"}
        assert client.request("label", "start toolbox end", timeout_s=WAIT_S) == {"message": "label accepted"}
        assert rec.calls[n:] == [("scan",), ("label", "start toolbox end")]
        g = len(rec.goals)
        send_goal(bus, 1.0)
        assert rec.wait(rec.goals, g + 1, WAIT_S)
        assert wait_for(lambda: beats, WAIT_S) and beats[0]["object"] == "toolbox"


def test_viewer_reads_status_but_cannot_control(remote):
    rec = remote["rec"]
    cfg = client_config(remote, "viewer")
    with Bus(cfg, listen=[]) as bus:
        beats = watch_status(bus)
        client = ControlClient(bus, remote["endpoint"])
        status = client.request("status", timeout_s=WAIT_S)                   # the status queryable
        assert status.pop("instance")["robot"] == remote["robot"] and status == STATUS
        assert client.answered_by is not None                                 # the viewer sees who answered
        assert wait_for(lambda: beats, WAIT_S) and beats[0]["state"] == "collecting"   # the heartbeat
        calls, goals = list(rec.calls), len(rec.goals)
        for op, text in (("scan", None), ("label", "start toolbox end"), ("abort", None), ("shutdown", None)):
            with pytest.raises(ControlError, match="took no"):
                client.request(op, text, timeout_s=3.0)
        send_goal(bus, 2.0)
        bus.delete("base_goal")
        assert not rec.wait(rec.goals, goals + 1, QUIET_S)
        assert rec.calls == calls and len(rec.goals) == goals


def test_client_without_certificate_gets_no_service(remote):
    rec = remote["rec"]
    d, robot = remote["dir"], remote["robot"]
    anonymous = d / "anonymous.json5"
    anonymous.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(d / "ca.pem")}}}}))
    z = ZenohConfig(listen=(), connect=(remote["endpoint"],), remote_access=True, config_file=str(anonymous))
    with pytest.raises(ConfigError, match="does not enable mutual TLS"):
        check_zenoh(ZenohConfig(connect=("tls/robot.example:7447",), remote_access=True, config_file=str(anonymous)))
    goals = len(rec.goals)
    for settings in (DefaultBusSettings(zenoh=z, robot=robot),                          # TLS, no certificate
                     DefaultBusSettings(zenoh=ZenohConfig(connect=(remote["endpoint"].replace("tls/", "tcp/"),)),
                                        robot=robot)):                                 # plain tcp to the TLS port
        with Bus(settings, listen=[], connect_timeout_s=1.0) as bus:
            beats = watch_status(bus)
            with pytest.raises(NoServiceError):
                ControlClient(bus, remote["endpoint"]).request("status", timeout_s=2.0)
            send_goal(bus, 3.0)
            assert not rec.wait(rec.goals, goals + 1, 0.5) and not beats
