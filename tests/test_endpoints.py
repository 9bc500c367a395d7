"""The endpoint parser of the wire layer: syntax, IPv6, ports, and what counts as loopback."""
from __future__ import annotations

import pytest

from labelbot.wire.endpoints import EndpointError, is_loopback, parse_endpoint


def test_parts_of_an_endpoint():
    ep = parse_endpoint("tls/[::1]:7447?prio=1-5;rel=1#iface=lo;so_sndbuf=65000")
    assert (ep.protocol, ep.host, ep.port, ep.is_tls) == ("tls", "::1", 7447, True)
    assert ep.metadata == {"prio": "1-5", "rel": "1"} and ep.config == {"iface": "lo", "so_sndbuf": "65000"}
    ep = parse_endpoint("tcp/robot.local:7447")
    assert (ep.host, ep.port, ep.is_tls, ep.is_loopback) == ("robot.local", 7447, False, False)
    assert parse_endpoint("unixsock-stream/tmp/labelbot.sock").host is None


@pytest.mark.parametrize("ep", ["tcp/127.0.0.1:7447", "tcp/127.8.9.10:0", "tls/[::1]:7447", "tcp/localhost:7447",
                                "quic/127.0.0.1:7447#iface=lo", "tcp/[::ffff:127.0.0.1]:7447",
                                "tcp/127.0.0.1:7447#bind=127.0.0.1:0"])
def test_loopback(ep):
    assert is_loopback(ep)


@pytest.mark.parametrize("ep", [
    "tcp/127.attacker.example:7462",     # a host name that starts with 127.
    "tcp/127.0.0.1.attacker.example:7462",
    "tcp/localhost.attacker.example:7447",
    "tcp/0.0.0.0:7447", "tcp/[::]:7447", "tls/192.168.1.5:7447", "tcp/10.0.0.1:7447",
    "tcp/127.0.0.1:7447#iface=eth0",     # bound to another interface
    "tcp/127.0.0.1:7447#bind=0.0.0.0:0",
    "unixsock-stream/tmp/x.sock",        # not an IP endpoint: never classified loopback
    "tcp/127.0.0.1",                     # malformed: never loopback either
])
def test_not_loopback(ep):
    assert not is_loopback(ep)


@pytest.mark.parametrize("ep, why", [
    ("127.0.0.1:7447", "must start with <protocol>/"),
    ("tcp/", "no address"),
    ("tcp/127.0.0.1", "needs <host>:<port>"),
    ("tcp/127.0.0.1:70000", "port '70000'"),
    ("tcp/127.0.0.1:x", "port 'x'"),
    ("tcp/::1:7447", "must be in brackets"),
    ("tcp/[::1:7447", "written [addr]:port"),
    ("tcp/[zz::1]:7447", "not an IPv6 address"),
    ("tcp/bad_host!:7447", "neither an IP address nor a host name"),
    ("tcp/127.0.0.1:7447#iface", "is not key=value"),
    ("tcp/127.0.0.1: 7447", "white space"),
    ("", "non-empty"),
])
def test_malformed(ep, why):
    with pytest.raises(EndpointError, match=why.replace("[", r"\[").replace("(", r"\(")):
        parse_endpoint(ep)
