"""Zenoh endpoints, parsed: ``<protocol>/<address>[?<metadata>][#<config>]``.

``address`` is ``<host>:<port>`` for the IP protocols (tcp, udp, tls, quic, ws), an IPv6 host in
brackets (``tcp/[::1]:7447``). Metadata and config are ``key=value`` pairs separated by ``;``
(``tcp/0.0.0.0:7447#iface=eth0``).

An endpoint is **loopback** only when its host is an IP literal in 127.0.0.0/8, ``::1`` (or an
IPv4-mapped 127.x) or exactly ``localhost``, and nothing binds it elsewhere (an ``iface`` other
than ``lo``, a ``bind`` address that is not loopback). ``tcp/127.attacker.example:7462`` is a host
name, not loopback; ``tcp/0.0.0.0:7447`` listens on every interface. Other protocols (unix sockets,
serial, ...) are never classified loopback.
"""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field

IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
TLS_PROTOCOLS = ("tls", "quic")          # protocols that carry TLS (certificates, mutual authentication)
LOOPBACK_INTERFACES = ("lo",)

_PROTOCOL = re.compile(r"[a-z][a-z0-9-]*")
_HOST_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?")


class EndpointError(ValueError):
    """An endpoint string does not follow ``<protocol>/<address>[?<metadata>][#<config>]``."""


@dataclass(frozen=True)
class Endpoint:
    """One parsed endpoint. ``host``/``port`` are None for protocols without an IP address."""

    text: str
    protocol: str
    address: str
    host: str | None = None
    port: int | None = None
    metadata: dict[str, str] = field(default_factory=dict)
    config: dict[str, str] = field(default_factory=dict)

    @property
    def is_tls(self) -> bool:
        return self.protocol in TLS_PROTOCOLS

    @property
    def is_loopback(self) -> bool:
        """Reachable from this machine only (see the module docstring)."""
        if self.host is None or not _is_loopback_host(self.host):
            return False
        iface = self.config.get("iface")
        if iface is not None and iface not in LOOPBACK_INTERFACES:
            return False
        bind = self.config.get("bind")
        if bind is not None:
            try:
                bind_host, _ = _split_host_port(bind)
            except EndpointError:
                return False
            if not _is_loopback_host(bind_host):
                return False
        return True


def _is_loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False                      # a host name: it resolves to whatever DNS says
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _split_host_port(address: str) -> tuple[str, int]:
    if address.startswith("["):
        end = address.find("]")
        if end < 0 or address[end + 1:end + 2] != ":":
            raise EndpointError(f"{address!r}: an IPv6 host is written [addr]:port")
        host, port_text = address[1:end], address[end + 2:]
        try:
            ipaddress.IPv6Address(host.split("%", 1)[0])
        except ValueError:
            raise EndpointError(f"{address!r}: {host!r} is not an IPv6 address") from None
    else:
        host, sep, port_text = address.rpartition(":")
        if not sep or not host:
            raise EndpointError(f"{address!r}: needs <host>:<port>")
        if ":" in host:
            raise EndpointError(f"{address!r}: an IPv6 host must be in brackets, e.g. [::1]:7447")
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            labels = host.split(".")
            if not all(_HOST_LABEL.fullmatch(label) for label in labels) or len(host) > 253:
                raise EndpointError(f"{address!r}: {host!r} is neither an IP address nor a host name") from None
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise EndpointError(f"{address!r}: port {port_text!r} is not 0..65535")
    return host, int(port_text)


def _pairs(text: str, what: str, endpoint: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in filter(None, text.split(";")):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise EndpointError(f"{endpoint!r}: {what} {item!r} is not key=value")
        out[key] = value
    return out


def parse_endpoint(text: str) -> Endpoint:
    """Parses one endpoint; raises :class:`EndpointError` saying what is wrong."""
    if not isinstance(text, str) or not text:
        raise EndpointError(f"{text!r}: an endpoint is a non-empty string like tcp/127.0.0.1:7447")
    if any(c.isspace() for c in text):
        raise EndpointError(f"{text!r}: contains white space")
    head, _, config_text = text.partition("#")
    head, _, metadata_text = head.partition("?")
    protocol, sep, address = head.partition("/")
    if not sep or not _PROTOCOL.fullmatch(protocol):
        raise EndpointError(f"{text!r}: must start with <protocol>/, e.g. tcp/127.0.0.1:7447 or tls/host:7447")
    if not address:
        raise EndpointError(f"{text!r}: no address after {protocol}/")
    metadata = _pairs(metadata_text, "metadata", text)
    config = _pairs(config_text, "config", text)
    host = port = None
    if protocol in IP_PROTOCOLS:
        try:
            host, port = _split_host_port(address)
        except EndpointError as exc:
            raise EndpointError(f"{text!r}: {exc}") from None
    return Endpoint(text=text, protocol=protocol, address=address, host=host, port=port,
                    metadata=metadata, config=config)


def is_loopback(text: str) -> bool:
    """True for a well-formed endpoint reachable from this machine only; False otherwise (also if malformed)."""
    try:
        return parse_endpoint(text).is_loopback
    except EndpointError:
        return False
